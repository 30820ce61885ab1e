"""Parameter models shared by several plugins (plugins compose them into their ``Params``)."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from baseloc_core.types import FloatArray, make_transform, rpy_matrix


class Mount(BaseModel):
    """Placement of the arm base frame A on the mobile base (frame M, origin on the floor)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    xyz_m: tuple[float, float, float] = Field(
        (0.0, 0.0, 1.0),
        description="Position of the arm base origin in the mobile-base frame, metres "
        "(z is the height above the floor).",
    )
    rpy_rad: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="Roll, pitch, yaw of the arm base on the mobile base, radians."
    )

    def transform(self) -> FloatArray:
        """M <- A transform (4, 4)."""
        return make_transform(rpy_matrix(self.rpy_rad), self.xyz_m)

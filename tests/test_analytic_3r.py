"""Tests of the ``analytic_3r`` kinematic model (closed-form 3R IK through the quartic).

Reference numbers: ``tests/data/wenger_3r.json`` (Wenger's orthogonal cuspidal arm, computed
independently twice). Random arms use seeded numpy generators.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pydantic
import pytest

from baseloc_core.errors import ConfigError
from baseloc_core.interfaces import KinematicTags
from baseloc_core.registry import load_plugin
from baseloc_core.testing import check_plugin
from baseloc_core.types import IKTargets
from baseloc_plugins.kinematics import analytic_3r
from baseloc_plugins.kinematics._analytic_3r_reference import (
    reference_forward,
    reference_jacobian,
    reference_link_frames,
    reference_polynomial,
    reference_solve_ik,
)
from baseloc_plugins.kinematics.analytic_3r import Analytic3R, DHTable

WENGER = json.loads((Path(__file__).parent / "data" / "wenger_3r.json").read_text())
EXAMPLES = WENGER["ik_examples"]
STRUCTURES = ["general", "a1_zero", "alpha1_zero", "alpha1_pi"]


def model(params: dict[str, Any] | None = None) -> Analytic3R:
    m = Analytic3R(params)
    m.setup()
    return m


def wrapped(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Largest joint difference modulo 2 pi (last axis)."""
    return np.asarray(np.abs((np.asarray(a) - b + np.pi) % (2 * np.pi) - np.pi).max(axis=-1))


def solutions(m: Analytic3R, points: np.ndarray) -> list[np.ndarray]:
    sol = m.solve_ik(IKTargets(points=np.asarray(points, dtype=float).reshape(-1, 3)))
    return [sol.q[i][sol.valid[i]] for i in range(sol.n_targets)]


def same_sets(
    a: np.ndarray | list[np.ndarray], b: np.ndarray | list[np.ndarray], tol: float
) -> bool:
    a, b = np.asarray(a).reshape(-1, 3), np.asarray(b).reshape(-1, 3)
    if len(a) != len(b):
        return False
    return all(wrapped(a, q).min() < tol for q in b) and all(wrapped(b, q).min() < tol for q in a)


def random_params(rng: np.random.Generator, convention: str, structure: str) -> dict[str, Any]:
    """A random arm; ``structure`` zeroes a1 or sets alpha1 to 0 or pi (both conventions)."""
    p: dict[str, Any] = {
        "convention": convention,
        "a": list(rng.uniform(-1, 1, 3)),
        "alpha": list(rng.uniform(-np.pi, np.pi, 3)),
        "d": list(rng.uniform(-1, 1, 3)),
        "theta_offset": list(rng.uniform(-np.pi, np.pi, 3)),
        "tool": list(rng.uniform(-1, 1, 3)),
    }
    first = 0 if convention == "standard" else 1  # list index of a1 / alpha1
    if structure == "a1_zero":
        p["a"][first] = 0.0
    elif structure == "alpha1_zero":
        p["alpha"][first] = 0.0
    elif structure == "alpha1_pi":
        p["alpha"][first] = math.pi
    return p


def dh_of(m: Analytic3R) -> DHTable:
    params = m.params
    assert isinstance(params, Analytic3R.Params)
    return params.dh()


def wenger_standard() -> dict[str, Any]:
    w = WENGER["params"]
    return {
        "convention": "standard",
        "a": [w["d2"], w["d3"], w["d4"]],
        "alpha": [-math.pi / 2, math.pi / 2, 0.0],
        "d": [0.0, w["r2"], w["r3"]],
    }


# ------------------------------------------------------------------ Wenger reference


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda e: str(e["p"]))
def test_wenger_ik_examples(example: dict[str, Any]) -> None:
    m = model({"preset": "wenger_orthogonal"})
    found = solutions(m, np.array(example["p"]))[0]
    expected = np.array(example["solutions"]).reshape(-1, 3)
    assert same_sets(found, expected, 1e-8)
    if len(expected):
        det = m.jacobian_det(found)
        for q_ref, det_ref in zip(expected, example["det_j"], strict=True):
            assert det[np.argmin(wrapped(found, q_ref))] == pytest.approx(det_ref, abs=1e-5)
    if "quartic" in example:
        ours = m.quartic_coefficients(np.array([example["p"]]))[0]
        ref = np.array(example["quartic"])
        scale = ours @ ref / (ref @ ref)
        np.testing.assert_allclose(ours, scale * ref, atol=1e-9 * np.abs(ours).max())


def test_plain_array_of_points() -> None:
    """``solve_ik(points)`` with an ``(n, 3)`` array, as the issue writes it."""
    m = model()
    points = np.array([example["p"] for example in EXAMPLES], dtype=float)
    plain, wrapped_ = m.solve_ik(points), m.solve_ik(IKTargets(points))
    np.testing.assert_array_equal(plain.valid, wrapped_.valid)
    np.testing.assert_array_equal(plain.q, wrapped_.q)
    for i, example in enumerate(EXAMPLES):
        expected = np.array(example["solutions"]).reshape(-1, 3)
        assert same_sets(plain.q[i][plain.valid[i]], expected, 1e-8)
    with pytest.raises(ValueError, match=r"\(n, 3\) array of tool points, not .* \(3,\)"):
        m.solve_ik(points[0])


def test_wenger_solution_count_grid() -> None:
    grid = WENGER["solution_count_grid"]
    x, z = np.meshgrid(grid["x"], grid["z"], indexing="ij")
    points = np.stack([x.ravel(), np.zeros(x.size), z.ravel()], axis=1)
    counts = model().solve_ik(IKTargets(points=points)).counts.reshape(x.shape)
    np.testing.assert_array_equal(counts, np.array(grid["counts"]))


def test_wenger_is_cuspidal_solutions_split_two_and_two() -> None:
    grid = WENGER["solution_count_grid"]
    x, z = np.meshgrid(grid["x"], grid["z"], indexing="ij")
    points = np.stack([x.ravel(), np.zeros(x.size), z.ravel()], axis=1)
    m = model()
    sol = m.solve_ik(IKTargets(points=points))
    four = np.nonzero(sol.counts == 4)[0]
    assert len(four) == (np.array(grid["counts"]) == 4).sum() > 0
    for i in four:
        signs = m.singularity_sign(sol.q[i])
        assert sorted(signs.tolist()) == [-1, -1, 1, 1]


CUSPS = WENGER["structure"]["cusp_points_rho_z"]


@pytest.mark.parametrize("cusp", CUSPS, ids=lambda c: f"rho={c[0]},z={c[1]}")
def test_wenger_cusp_points_are_triple_roots(cusp: list[float]) -> None:
    """At a cusp point three IK solutions meet (a fold has two): three roots of the quartic
    coincide, and the solution there sits on the singularity, det J = 0."""
    m = model()
    point = np.array([[cusp[0], 0.0, cusp[1]]])
    t = np.roots(m.quartic_coefficients(point)[0])
    theta3 = 2.0 * np.arctan(t)  # complex where rounding of the 8-digit cusp splits the root
    gap = np.abs(theta3[:, None] - theta3[None, :])
    triple = [i for i in range(4) if np.sort(gap[i])[2] < 5e-3]  # itself and two others
    assert len(triple) == 3
    assert gap[np.setdiff1d(np.arange(4), triple)[0], triple].min() > 0.5
    q = solutions(m, point)[0]
    det = m.jacobian_det(q)
    meeting = int(np.argmin(np.abs(det)))
    assert abs(det[meeting]) < 1e-3 and np.delete(np.abs(det), meeting).min() > 1.0
    merged = float(np.mean(theta3[triple].real))
    assert abs((q[meeting, 2] - merged + np.pi) % (2 * np.pi) - np.pi) < 5e-3


@pytest.mark.parametrize("cusp", CUSPS, ids=lambda c: f"rho={c[0]},z={c[1]}")
def test_wenger_four_solution_region_pinches_at_the_cusps(cusp: list[float]) -> None:
    """Around a cusp the 4-solution region is a wedge between two fold curves that meet
    tangentially: it touches every small circle about the cusp but fills a vanishing share
    of it (about sqrt(radius)), where a smooth fold boundary would fill half."""
    m = model()
    angle = np.linspace(0.0, 2 * np.pi, 7200, endpoint=False)
    share = []
    for radius in (0.02, 0.002):
        ring = np.stack(
            [
                cusp[0] + radius * np.cos(angle),
                np.zeros_like(angle),
                cusp[1] + radius * np.sin(angle),
            ],
            axis=1,
        )
        counts = m.solve_ik(IKTargets(ring)).counts
        assert set(counts.tolist()) == {2, 4}
        share.append(float(np.mean(counts == 4)))
    assert share[0] < 0.1 and share[1] < share[0] / 2


def _aspects(m: Analytic3R, n: int) -> tuple[np.ndarray, dict[int, int]]:
    """Aspects on an ``n x n`` grid of (q2, q3) over [-pi, pi)^2: the connected regions
    where det J keeps its sign, the grid glued into a torus (det J does not depend on q1,
    so these are the aspects of the whole joint space). Labels ``(n, n)`` and the sign of
    det J in each aspect."""
    from scipy import ndimage

    g = -np.pi + (np.arange(n) + 0.5) * (2 * np.pi / n)
    q2, q3 = np.meshgrid(g, g, indexing="ij")
    sign = m.singularity_sign(np.stack([np.zeros(n * n), q2.ravel(), q3.ravel()], axis=1))
    sign = sign.reshape(n, n)
    assert (sign != 0).all()
    labels = np.zeros((n, n), dtype=int)
    sign_of: dict[int, int] = {}
    for s in (-1, 1):
        lab, count = ndimage.label(sign == s)  # face neighbours inside the square
        offset = int(labels.max())
        labels[lab > 0] = lab[lab > 0] + offset
        sign_of.update({offset + k: s for k in range(1, count + 1)})
    parent = {k: k for k in sign_of}

    def root(k: int) -> int:
        while parent[k] != k:
            k = parent[k]
        return k

    # cells facing each other across q2 = +-pi or q3 = +-pi are neighbours too
    for a, b in ((labels[0], labels[-1]), (labels[:, 0], labels[:, -1])):
        for i, j in zip(a.tolist(), b.tolist(), strict=True):
            if sign_of[i] == sign_of[j]:
                parent[root(i)] = root(j)
    glued = np.vectorize(root)(labels)
    return glued, {k: sign_of[k] for k in np.unique(glued).tolist()}


def test_wenger_aspects() -> None:
    """Two aspects, as the reference says, one for each sign of det J; every target with
    four solutions has two in each aspect, so two solutions of one target lie in one
    aspect and are joined without crossing a singularity (the arm is cuspidal)."""
    m = model()
    n = 360
    labels, sign_of = _aspects(m, n)
    assert len(sign_of) == WENGER["structure"]["aspects"] == 2
    assert sorted(sign_of.values()) == [-1, 1]
    grid = WENGER["solution_count_grid"]
    x, z = np.meshgrid(grid["x"], grid["z"], indexing="ij")
    points = np.stack([x.ravel(), np.zeros(x.size), z.ravel()], axis=1)
    sol = m.solve_ik(IKTargets(points))
    four = np.nonzero(sol.counts == 4)[0]
    assert len(four) == (np.array(grid["counts"]) == 4).sum()
    for i in four:
        cell = np.floor((sol.q[i, :, 1:] + np.pi) % (2 * np.pi) / (2 * np.pi / n)).astype(int)
        aspects = labels[cell[:, 0] % n, cell[:, 1] % n]
        assert sorted(np.unique(aspects, return_counts=True)[1].tolist()) == [2, 2]


def test_wenger_jacobian_determinant_formula() -> None:
    w = WENGER["params"]
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, (200, 3))
    c2, c3, s3 = np.cos(q[:, 1]), np.cos(q[:, 2]), np.sin(q[:, 2])
    d2, d3, d4, r2 = w["d2"], w["d3"], w["d4"], w["r2"]
    expected = d4 * (d3 + c3 * d4) * (d2 * s3 + c2 * (d3 * s3 - r2 * c3))
    np.testing.assert_allclose(model().jacobian_det(q), expected, atol=1e-12)


def test_wenger_forward_formula() -> None:
    w = WENGER["params"]
    q = np.random.default_rng(1).uniform(-np.pi, np.pi, (100, 3))
    c1, s1, c2, s2 = np.cos(q[:, 0]), np.sin(q[:, 0]), np.cos(q[:, 1]), np.sin(q[:, 1])
    c3, s3 = np.cos(q[:, 2]), np.sin(q[:, 2])
    u = w["d3"] + w["d4"] * c3
    big_a = w["d2"] + c2 * u + w["r3"] * s2
    big_b = w["r2"] + w["d4"] * s3
    expected = np.stack(
        [c1 * big_a - s1 * big_b, s1 * big_a + c1 * big_b, w["r3"] * c2 - s2 * u], 1
    )
    np.testing.assert_allclose(model().forward(q)[:, :3, 3], expected, atol=1e-12)


def test_wenger_modified_and_standard_forms_agree() -> None:
    modified, standard = model({"preset": "wenger_orthogonal"}), model(wenger_standard())
    q = np.random.default_rng(2).uniform(-np.pi, np.pi, (100, 3))
    np.testing.assert_allclose(modified.forward(q), standard.forward(q), atol=1e-12)
    points = modified.forward(q)[:, :3, 3]
    for a, b in zip(solutions(modified, points), solutions(standard, points), strict=True):
        assert same_sets(a, b, 1e-9)


# ------------------------------------------------------------------------ random arms


@pytest.mark.parametrize("structure", STRUCTURES)
@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_random_arms_ik_of_fk_contains_q(convention: str, structure: str) -> None:
    rng = np.random.default_rng(STRUCTURES.index(structure) + 10 * (convention == "modified"))
    for _ in range(15):
        m = model(random_params(rng, convention, structure))
        q = rng.uniform(-np.pi, np.pi, (200, 3))
        points = m.forward(q)[:, :3, 3]
        sol = m.solve_ik(IKTargets(points=points))
        distance = wrapped(sol.q, q[:, None, :])
        distance[~sol.valid] = np.inf
        assert (distance.min(axis=1) < 1e-7).all()
        reproduced = m.forward(sol.q[sol.valid])[:, :3, 3]
        expected = np.repeat(points, sol.counts, axis=0)
        assert np.linalg.norm(reproduced - expected, axis=1).max() < 1e-9


@pytest.mark.parametrize("structure", STRUCTURES)
@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_random_arms_fk_of_ik_reproduces_random_points(convention: str, structure: str) -> None:
    rng = np.random.default_rng(7 + STRUCTURES.index(structure) + 10 * (convention == "modified"))
    total = 0
    for _ in range(15):
        m = model(random_params(rng, convention, structure))
        points = rng.uniform(-m.reach_m, m.reach_m, (300, 3)) / 2
        sol = m.solve_ik(IKTargets(points=points))
        assert np.isnan(sol.q[~sol.valid]).all()
        assert (np.diff(sol.valid.astype(int), axis=1) <= 0).all()  # valid slots first
        assert set(np.unique(sol.counts)) <= {0, 1, 2, 3, 4}
        reproduced = m.forward(sol.q[sol.valid])[:, :3, 3]
        expected = np.repeat(points, sol.counts, axis=0)
        assert np.linalg.norm(reproduced - expected, axis=1).max(initial=0.0) < 1e-9
        total += int(sol.counts.sum())
    assert total > 300


@pytest.mark.parametrize("structure", STRUCTURES)
@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_reference_and_fast_ik_agree(convention: str, structure: str) -> None:
    rng = np.random.default_rng(11 + STRUCTURES.index(structure) + 10 * (convention == "modified"))
    for _ in range(6):
        m = model(random_params(rng, convention, structure))
        points = np.vstack(
            [
                m.forward(rng.uniform(-np.pi, np.pi, (5, 3)))[:, :3, 3],
                rng.uniform(-m.reach_m, m.reach_m, (5, 3)) / 2,
            ]
        )
        fast = solutions(m, points)
        params = m.params
        assert isinstance(params, Analytic3R.Params)
        for point, found in zip(points, fast, strict=True):
            assert same_sets(found, reference_solve_ik(params, point), 1e-7)
        ours = m.quartic_coefficients(points)
        theirs = np.array([reference_polynomial(params.dh(), p) for p in points])
        scale = (ours * theirs).sum(axis=1) / (theirs * theirs).sum(axis=1)
        np.testing.assert_allclose(ours, scale[:, None] * theirs, atol=1e-9 * np.abs(ours).max())


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_forward_matches_textbook_dh_products(convention: str) -> None:
    rng = np.random.default_rng(5)
    for _ in range(10):
        m = model(random_params(rng, convention, "general"))
        q = rng.uniform(-np.pi, np.pi, (10, 3))
        expected = np.array([reference_forward(dh_of(m), qi) for qi in q])
        np.testing.assert_allclose(m.forward(q), expected, atol=1e-12)


def test_jacobian_determinant_matches_finite_differences() -> None:
    rng = np.random.default_rng(6)
    m = model(random_params(rng, "modified", "general"))
    q = rng.uniform(-np.pi, np.pi, (20, 3))
    h = 1e-6
    jac = np.stack(
        [
            (m.forward(q + h * e)[:, :3, 3] - m.forward(q - h * e)[:, :3, 3]) / (2 * h)
            for e in np.eye(3)
        ],
        axis=2,
    )
    np.testing.assert_allclose(m.jacobian_det(q), np.linalg.det(jac), atol=1e-7)
    np.testing.assert_array_equal(m.singularity_sign(q), np.sign(np.linalg.det(jac)))


# ---------------------------------------------------- closed-form paths vs the reference


@pytest.mark.parametrize("structure", STRUCTURES)
@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_closed_form_kinematics_match_the_reference(convention: str, structure: str) -> None:
    """forward, link_frames, the IK's tool point and Jacobian, jacobian_det and
    singularity_sign against the textbook DH products of the reference, to 1e-12."""
    rng = np.random.default_rng(20 + STRUCTURES.index(structure) + 10 * (convention == "modified"))
    special = [[math.pi, -math.pi, 0.0], [0.0, math.pi, -math.pi], [7.0, -7.0, 2 * math.pi]]
    for _ in range(5):
        m = model(random_params(rng, convention, structure))
        dh = dh_of(m)
        q = np.vstack([rng.uniform(-np.pi, np.pi, (40, 3)), special])
        poses = np.array([reference_forward(dh, qi) for qi in q])
        np.testing.assert_allclose(m.forward(q), poses, atol=1e-12)
        frames = m.link_frames(q)
        assert frames.shape == (len(q), 4, 4, 4)
        reference_frames = [reference_link_frames(dh, qi) for qi in q]
        np.testing.assert_allclose(frames, reference_frames, atol=1e-12)
        # the IK works in frame B (joint frame 1 at q1 = 0) raised by d1 along axis 1
        local = reference_link_frames(dh, np.zeros(3))[1]
        local[:3, 3] += dh.d[0] * local[:3, 2]
        point, jac = m._local_tool_and_jacobian((q + dh.theta_offset).T)
        np.testing.assert_allclose(
            point.T @ local[:3, :3].T + local[:3, 3], poses[:, :3, 3], atol=1e-12
        )
        reference_jac = np.array([reference_jacobian(dh, qi) for qi in q])
        np.testing.assert_allclose(local[:3, :3] @ jac, reference_jac, atol=1e-12)
        det = np.linalg.det(reference_jac)
        np.testing.assert_allclose(m.jacobian_det(q), det, atol=1e-12)
        away = np.abs(det) > 1e-6
        assert away.sum() > 30
        np.testing.assert_array_equal(m.singularity_sign(q)[away], np.sign(det[away]))


def test_half_angle_cosine_and_sine() -> None:
    angles = np.concatenate(
        [
            np.random.default_rng(21).uniform(-10.0, 10.0, 10000),
            [0.0, math.pi, -math.pi, math.pi / 2, 3 * math.pi, 1e-300, -1e-300],
        ]
    )
    c, s = analytic_3r._cos_sin(angles)
    np.testing.assert_allclose(c, np.cos(angles), rtol=0, atol=1e-15)
    np.testing.assert_allclose(s, np.sin(angles), rtol=0, atol=1e-15)


def _quartics(rng: np.random.Generator, kind: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Monic quartics ``(4, n)`` (the coefficients after the leading 1) whose roots have the
    structure ``kind``, and their real roots ``(n, 4)`` (NaN for complex ones). Real roots
    are at least 0.3 apart, complex ones at least 0.1 off the real axis; close complex
    pairs are where Ferrari's factorisation is ill-conditioned (the eigenvalue fallback)."""
    r0, r1, r2, r3 = np.cumsum(rng.uniform(0.3, 1.2, (4, n)), axis=0) - 2.5
    u, v = np.cumsum(rng.uniform(0.3, 1.2, (2, n)), axis=0)
    z0, z1 = rng.uniform(-2.0, 2.0, (2, n)) + 1j * rng.uniform(0.1, 2.0, (2, n))
    roots = {
        "four real": [r0, r1, r2, r3],
        "two real and a pair": [r0, r1, z0, z0.conj()],
        "two pairs": [z0, z0.conj(), z1, z1.conj()],
        "two close pairs": [z0, z0.conj(), z0 + 1e-3 * z1, (z0 + 1e-3 * z1).conj()],
        "biquadratic": [u, -u, v, -v],
        "double and two real": [r0, r0, r1, r2],
        "two doubles": [r0, r0, r1, r1],
    }[kind]
    every = np.stack(np.broadcast_arrays(*roots), axis=1).astype(complex)
    monic = np.array([np.poly(row).real[1:] for row in every]).T
    return monic, np.where(every.imag == 0.0, every.real, np.nan)


@pytest.mark.parametrize(
    "kind",
    [
        "four real",
        "two real and a pair",
        "two pairs",
        "two close pairs",
        "biquadratic",
        "double and two real",
        "two doubles",
    ],
)
def test_closed_form_quartic_roots(kind: str) -> None:
    """Ferrari's factorisation (with its eigenvalue fallback) finds every real root and no
    other; simple roots to 1e-10, double roots (split by rounding) to 1e-6."""
    monic, expected = _quartics(np.random.default_rng(22), kind, 2000)
    found = analytic_3r._real_quartic_roots(monic).T
    tol = 1e-6 if "double" in kind else 1e-10
    for got, want in zip(found, expected, strict=True):
        got, want = got[np.isfinite(got)], want[np.isfinite(want)]
        assert all(np.abs(got - w).min(initial=np.inf) < tol for w in want)
        assert all(np.abs(want - g).min(initial=np.inf) < tol for g in got)


def test_eigenvalue_fallback_gives_the_same_solutions(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every quartic through the companion-matrix eigenvalues: the same IK solutions."""
    rng = np.random.default_rng(23)
    arms = [model(random_params(rng, c, "general")) for c in ("standard", "modified") * 3]
    cases = []
    for m in arms:
        points = np.vstack(
            [
                m.forward(rng.uniform(-np.pi, np.pi, (100, 3)))[:, :3, 3],
                rng.uniform(-m.reach_m, m.reach_m, (100, 3)) / 2,
            ]
        )
        cases.append((m, points, solutions(m, points)))
    monkeypatch.setattr(analytic_3r, "_BACKWARD_TOL", -1.0)
    for m, points, closed_form in cases:
        for a, b in zip(closed_form, solutions(m, points), strict=True):
            assert same_sets(a, b, 1e-9)


# ---------------------------------------------------------------------- special cases


def test_theta3_pi_root_leading_coefficient_zero() -> None:
    m = model()
    q = np.array([[0.3, 0.4, math.pi], [-2.0, 1.0, -math.pi]])
    points = m.forward(q)[:, :3, 3]
    quartic = m.quartic_coefficients(points)
    assert np.abs(quartic[:, 0]).max() < 1e-12 * np.abs(quartic).max()
    for qi, found in zip(q, solutions(m, points), strict=True):
        assert wrapped(found, qi).min() < 1e-9


def test_theta3_pi_root_on_random_arms_with_offsets() -> None:
    rng = np.random.default_rng(12)
    for convention in ("standard", "modified"):
        m = model(random_params(rng, convention, "general"))
        q = rng.uniform(-np.pi, np.pi, (20, 3))
        q[:, 2] = math.pi - dh_of(m).theta_offset[2]  # DH angle theta3 = pi
        points = m.forward(q)[:, :3, 3]
        for qi, found in zip(q, solutions(m, points), strict=True):
            assert wrapped(found, qi).min() < 1e-8


def test_angles_exactly_pi() -> None:
    m = model()
    values = [-math.pi, 0.0, math.pi]
    q = np.array([[a, b, c] for a in values for b in values for c in values])
    points = m.forward(q)[:, :3, 3]
    for qi, found in zip(q, solutions(m, points), strict=True):
        assert wrapped(found, qi).min() < 1e-9
        assert (np.abs(found) <= math.pi).all()


def test_target_on_joint1_axis() -> None:
    m = model()
    theta3 = math.asin(-2.0 / 3.0)  # r2 + d4 s3 = 0 and d2 + c2 (d3 + d4 c3) = 0: x = y = 0
    theta2 = math.acos(-1.0 / (2.0 + 1.5 * math.cos(theta3)))
    q = np.array([[0.7, theta2, theta3], [-1.2, -theta2, theta3]])
    points = m.forward(q)[:, :3, 3]
    assert np.abs(points[:, :2]).max() < 1e-12
    for qi, point, found in zip(q, points, solutions(m, points), strict=True):
        assert len(found) >= 1
        assert np.linalg.norm(m.forward(found)[:, :3, 3] - point, axis=1).max() < 1e-9
        assert wrapped(found[:, 1:], qi[1:]).min() < 1e-7  # theta1 is free on the axis
    # exact on-axis targets of random standard arms (axis 1 is the z axis of A): no crash
    rng = np.random.default_rng(13)
    for _ in range(10):
        m = model(random_params(rng, "standard", "general"))
        points = np.stack([np.zeros(9), np.zeros(9), np.linspace(-2, 2, 9)], axis=1)
        for point, found in zip(points, solutions(m, points), strict=True):
            assert np.linalg.norm(m.forward(found)[:, :3, 3] - point, axis=1).max(initial=0) < 1e-9


def test_fold_singularity_targets() -> None:
    """Targets on a fold (double root; roots come out with imaginary parts ~ sqrt(eps))."""
    rng = np.random.default_rng(18)
    tried = 0
    for arm in range(20):
        m = model(random_params(rng, ["standard", "modified"][arm % 2], "general"))
        q1, q3 = rng.uniform(-np.pi, np.pi, 2)
        grid = np.linspace(-np.pi, np.pi, 65)
        det = m.jacobian_det(np.stack([np.full(65, q1), grid, np.full(65, q3)], axis=1))
        crossings = np.nonzero(det[:-1] * det[1:] < 0)[0]
        if not len(crossings):
            continue
        lo, hi = grid[crossings[0]], grid[crossings[0] + 1]
        for _ in range(60):  # bisection on det J = 0 along q2
            mid = (lo + hi) / 2
            if (
                m.jacobian_det(np.array([[q1, lo, q3]]))[0]
                * m.jacobian_det(np.array([[q1, mid, q3]]))[0]
                <= 0
            ):
                hi = mid
            else:
                lo = mid
        q = np.array([q1, (lo + hi) / 2, q3])
        point = m.forward(q[None])[0, :3, 3]
        found = solutions(m, point)[0]
        assert wrapped(found, q).min() < 1e-4  # a fold fixes q only to ~sqrt(precision)
        assert np.linalg.norm(m.forward(found)[:, :3, 3] - point, axis=1).max() < 1e-9
        tried += 1
    assert tried >= 5


def test_unreachable_and_invalid_targets_have_no_solution() -> None:
    m = model()
    points = np.array(
        [[100.0, 0.0, 0.0], [0.0, 0.0, 0.0], [3.5, 0.0, 3.0], [4.5, 0.0, 1.5], [np.nan, 0, 0]]
    )
    sol = m.solve_ik(IKTargets(points=points))
    assert sol.q.shape == (5, 4, 3) and sol.valid.shape == (5, 4)
    assert not sol.valid.any() and np.isnan(sol.q).all()
    empty = m.solve_ik(IKTargets(points=np.zeros((0, 3))))
    assert empty.q.shape == (0, 4, 3)


def test_joint_limits_select_in_range_representatives() -> None:
    wide = model()
    narrow = model({"joint_lower": [0.0, -1.0, -2.0], "joint_upper": [2 * math.pi, 1.0, 2.0]})
    rng = np.random.default_rng(14)
    points = wide.forward(rng.uniform(-np.pi, np.pi, (300, 3)))[:, :3, 3]
    lower, upper = narrow.joint_limits
    for all_q, limited in zip(solutions(wide, points), solutions(narrow, points), strict=True):
        assert ((limited >= lower) & (limited <= upper)).all()
        inside = [
            q for q in all_q if -1.0 <= q[1] <= 1.0 and -2.0 <= q[2] <= 2.0
        ]  # every angle of joint 1 has a representative in [0, 2 pi]
        assert same_sets(limited, inside, 1e-12)


def test_degenerate_arm_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="axes of joints 1 and 2 coincide"):
        model({"convention": "standard", "a": [0, 1, 1], "alpha": [math.pi, 1, 0], "d": [0, 1, 0]})
    with pytest.raises(ConfigError, match="axes of joints 1 and 2 coincide"):
        model({"convention": "modified", "a": [1, 0, 1], "alpha": [0.5, 0, 1], "d": [0, 1, 0]})
    with pytest.raises(ConfigError, match="tool point lies on axis 3"):
        model({"convention": "modified", "a": [0, 1, 2], "alpha": [0, 1, 1], "d": [0, 1, 0]})
    with pytest.raises(ConfigError, match="all three axes are parallel"):
        model({"convention": "standard", "a": [1, 1, 1], "alpha": [0, 0, 0], "d": [0, 0.5, 0]})


def test_params_validation() -> None:
    with pytest.raises(pydantic.ValidationError, match="preset 'wenger_orthogonal' fills"):
        Analytic3R({"preset": "wenger_orthogonal", "a": [1, 1, 1]})
    with pytest.raises(pydantic.ValidationError, match="alpha missing"):
        Analytic3R({"a": [1, 1, 1], "d": [0, 0, 0]})
    with pytest.raises(pydantic.ValidationError, match="joint_lower exceeds joint_upper"):
        Analytic3R({"joint_lower": [1, 0, 0], "joint_upper": [0, 1, 1]})
    with pytest.raises(pydantic.ValidationError, match="Extra inputs are not permitted"):
        Analytic3R({"a1": 1.0})
    for name, field in Analytic3R.Params.model_fields.items():
        if name not in ("preset", "convention", "mount"):
            assert any(u in (field.description or "") for u in ("metres", "radians")), name


def test_load_through_registry() -> None:
    m = load_plugin("baseloc.kinematic_models", "analytic_3r", {"preset": "wenger_orthogonal"})
    assert isinstance(m, Analytic3R)
    with pytest.raises(ConfigError, match="axes of joints 1 and 2 coincide"):
        load_plugin(
            "baseloc.kinematic_models",
            "analytic_3r",
            {"a": [0, 1, 1], "alpha": [0, 1, 0], "d": [0, 1, 0]},
        )
    with pytest.raises(ConfigError, match="preset"):
        load_plugin(
            "baseloc.kinematic_models",
            "analytic_3r",
            {"preset": "wenger_orthogonal", "d": [0, 0, 0]},
        )


# ------------------------------------------------------------- properties, geometry


def test_tags_and_properties() -> None:
    m = model({"mount": {"xyz_m": [0.1, 0.2, 0.9]}, "pedestal_m": 0.9})
    assert m.tags() == KinematicTags(
        supports_orientation=False,
        exact_ik=True,
        accepts_seeds=False,
        singularity_sign=True,
        exports_urdf=True,
    )
    assert (m.dof, m.max_solutions, m.name) == (3, 4, "analytic_3r")
    lower, upper = m.joint_limits
    np.testing.assert_array_equal(lower, -np.pi * np.ones(3))
    np.testing.assert_array_equal(upper, np.pi * np.ones(3))
    np.testing.assert_allclose(m.mount[:3, 3], [0.1, 0.2, 0.9])
    q = np.random.default_rng(15).uniform(-np.pi, np.pi, (2000, 3))
    assert np.linalg.norm(m.forward(q)[:, :3, 3], axis=1).max() <= m.reach_m
    # a tight bound: the true maximum for this arm is sqrt(49/4 + 3 sqrt(10)) = 4.6623 m,
    # at q2 = 0, tan q3 = 1/3 (docs/paper_scenario.md); the segment sum d2 + r2 + d3 + d4
    # = 5.5 m is the loose one
    farthest = m.forward(np.array([[0.0, 0.0, math.atan(1.0 / 3.0)]]))[0, :3, 3]
    assert np.linalg.norm(farthest) == pytest.approx(math.sqrt(12.25 + 3 * math.sqrt(10)))
    assert 4.6622 <= m.reach_m <= 4.6623 + 0.02


def _dh_chain_points(dh: DHTable, q: np.ndarray) -> list[np.ndarray]:
    """Every point of the textbook DH chain where an elementary translation ends."""
    pose, points = np.eye(4), [np.zeros(3)]
    for i in range(3):
        theta = q[i] + dh.theta_offset[i]
        rz, rx = np.eye(4), np.eye(4)
        rz[:2, :2] = [[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]]
        rx[1:3, 1:3] = [[math.cos(dh.alpha[i]), -math.sin(dh.alpha[i])],
                        [math.sin(dh.alpha[i]), math.cos(dh.alpha[i])]]  # fmt: skip
        tz, tx = np.eye(4), np.eye(4)
        tz[2, 3], tx[0, 3] = dh.d[i], dh.a[i]
        steps = [rz, tz, tx, rx] if dh.convention == "standard" else [rx, tx, rz, tz]
        for step in steps:
            pose = pose @ step
            points.append(pose[:3, 3].copy())
    points.append((pose @ np.array([*dh.tool, 1.0]))[:3])
    return points


@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_geometry_capsules_run_along_the_dh_chain(convention: str) -> None:
    rng = np.random.default_rng(16 + (convention == "modified"))
    for _ in range(5):
        m = model({**random_params(rng, convention, "general"), "pedestal_m": 0.5})
        geometry = m.geometry()
        q = rng.uniform(-np.pi, np.pi, (4, 3))
        frames = m.link_frames(q)
        for k, qk in enumerate(q):
            ends = []
            for s in geometry.shapes:
                f = frames[k, s.frame]
                ends.append([f[:3, :3] @ np.array(p) + f[:3, 3] for p in (s.p0, s.p1)])
            arm = [e for s, e in zip(geometry.shapes, ends, strict=True) if s.name != "pedestal"]
            chain = _dh_chain_points(dh_of(m), qk)
            chain = [
                p for i, p in enumerate(chain) if i == 0 or np.linalg.norm(p - chain[i - 1]) > 1e-12
            ]
            assert len(arm) == len(chain) - 1
            for (p0, p1), c0, c1 in zip(arm, chain[:-1], chain[1:], strict=True):
                np.testing.assert_allclose(p0, c0, atol=1e-12)
                np.testing.assert_allclose(p1, c1, atol=1e-12)
            np.testing.assert_allclose(arm[-1][1], m.forward(qk[None])[0, :3, 3], atol=1e-12)
            pedestal = ends[[s.name for s in geometry.shapes].index("pedestal")]
            np.testing.assert_allclose(pedestal[1], [0, 0, -0.5], atol=1e-15)


def test_geometry_base_shapes_and_self_collision_pairs() -> None:
    m = model({"pedestal_m": 1.0, "link_radius_m": 0.08})
    geometry = m.geometry()
    names = [s.name for s in geometry.shapes]
    assert names == ["pedestal", "link1_a1", "link2_d2", "link2_a2", "link3_tool"]
    assert all(s.radius == 0.08 and s.kind == "capsule" for s in geometry.shapes)
    assert [names[i] for i in geometry.base_shapes] == ["pedestal"]
    pairs = {(names[i], names[j]) for i, j in geometry.self_collision_pairs}
    assert pairs == {
        ("pedestal", "link2_d2"),
        ("pedestal", "link2_a2"),
        ("pedestal", "link3_tool"),
        ("link1_a1", "link3_tool"),
    }
    # a link without a segment: its neighbours' touching capsules are not a pair
    m = model({"convention": "modified", "a": [0, 0, 1], "alpha": [0, 1, 0], "d": [0.5, 0.7, 0],
               "tool": [1, 0, 0]})  # fmt: skip
    names = [s.name for s in m.geometry().shapes]
    assert names == ["link0_d1", "link2_d2", "link2_a2", "link3_tool"]
    pairs = {(names[i], names[j]) for i, j in m.geometry().self_collision_pairs}
    assert pairs == {("link0_d1", "link2_a2"), ("link0_d1", "link3_tool")}


@pytest.mark.parametrize("convention", ["wenger", "standard", "modified"])
def test_passes_the_contract_checks(convention: str) -> None:
    params: dict[str, Any] = {
        "pedestal_m": 0.5,
        "joint_lower": [-2, -1, -3],
        "joint_upper": [2, 1, 3],
    }
    if convention != "wenger":
        params.update(random_params(np.random.default_rng(19), convention, "general"))
    assert "urdf" in check_plugin(Analytic3R(params))


def test_import_does_not_load_pinocchio() -> None:
    code = (
        "import sys, baseloc_plugins.kinematics.analytic_3r as m; m.Analytic3R().setup(); "
        "assert 'pinocchio' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("case", ["wenger", "standard", "modified"])
def test_urdf_matches_forward_and_geometry(case: str) -> None:
    pin = pytest.importorskip("pinocchio")
    rng = np.random.default_rng(17 + ["wenger", "standard", "modified"].index(case))
    params: dict[str, Any] = {
        "pedestal_m": 0.8,
        "joint_lower": [-3, -2, -1],
        "joint_upper": [3, 2, 1],
    }
    if case != "wenger":
        params.update(random_params(rng, case, "general"))
    m = model(params)
    description = m.urdf()
    assert description.joint_names == ("joint1", "joint2", "joint3")
    pmodel = pin.buildModelFromXML(description.urdf_xml)
    geom = pin.buildGeomFromUrdfString(pmodel, description.urdf_xml, pin.COLLISION)
    data, gdata = pmodel.createData(), geom.createData()
    assert [pmodel.names[i] for i in range(1, 4)] == list(description.joint_names)
    np.testing.assert_allclose(pmodel.lowerPositionLimit, [-3, -2, -1])
    np.testing.assert_allclose(pmodel.upperPositionLimit, [3, 2, 1])
    assert all(pmodel.inertias[i].mass > 0 for i in range(1, 4))
    tool = pmodel.getFrameId(description.tool_frame)
    shapes = m.geometry().shapes
    assert len(geom.geometryObjects) == len(shapes)
    for q in rng.uniform(-1, 1, (20, 3)):
        pin.framesForwardKinematics(pmodel, data, q)
        np.testing.assert_allclose(data.oMf[tool].homogeneous, m.forward(q[None])[0], atol=1e-9)
        pin.updateGeometryPlacements(pmodel, data, geom, gdata, q)
        frames = m.link_frames(q[None])[0]
        for k, (obj, shape) in enumerate(zip(geom.geometryObjects, shapes, strict=True)):
            assert type(obj.geometry).__name__ == "Capsule"
            assert obj.geometry.radius == pytest.approx(shape.radius)
            half = obj.geometry.halfLength
            theirs = [gdata.oMg[k].act(np.array([0.0, 0.0, h])) for h in (-half, half)]
            f = frames[shape.frame]
            ours = [f[:3, :3] @ np.array(p) + f[:3, 3] for p in (shape.p0, shape.p1)]
            np.testing.assert_allclose(theirs, ours, atol=1e-9)
    geom.addAllCollisionPairs()
    pin.removeCollisionPairsFromXML(pmodel, geom, description.srdf_xml)
    pairs = {tuple(sorted((p.first, p.second))) for p in geom.collisionPairs}
    assert pairs == set(m.geometry().self_collision_pairs)


def test_urdf_full_turn_joints_are_continuous() -> None:
    """A range of 2 pi or more is a continuous joint in the URDF (Pinocchio: nq = 2, cos
    and sin), so angles beyond pi, as the planner's unwrapped joint paths have, are legal
    configurations of the export too."""
    pin = pytest.importorskip("pinocchio")
    m = model({"joint_lower": [-math.pi, -1.0, 0.0], "joint_upper": [math.pi, 1.0, 2 * math.pi]})
    description = m.urdf()
    pmodel = pin.buildModelFromXML(description.urdf_xml)
    assert [pmodel.joints[i].nq for i in range(1, 4)] == [2, 1, 2]
    np.testing.assert_allclose(pmodel.lowerPositionLimit[2], -1.0)
    np.testing.assert_allclose(pmodel.upperPositionLimit[2], 1.0)
    data = pmodel.createData()
    tool = pmodel.getFrameId(description.tool_frame)
    for q in ([3.86, 0.5, 3.25], [-4.0, -1.0, 7.0]):
        cs = [math.cos(q[0]), math.sin(q[0]), q[1], math.cos(q[2]), math.sin(q[2])]
        pin.framesForwardKinematics(pmodel, data, np.array(cs))
        np.testing.assert_allclose(
            data.oMf[tool].homogeneous, m.forward(np.array([q]))[0], atol=1e-12
        )


def test_extent_bounds_every_capsule_point() -> None:
    rng = np.random.default_rng(77)
    for structure in STRUCTURES:
        m = model(random_params(rng, "standard", structure))
        geo = m.geometry()
        q = rng.uniform(-np.pi, np.pi, (500, 3))
        frames = m.link_frames(q)
        for shape in geo.shapes:
            f = frames[:, shape.frame]
            for p in (shape.p0, shape.p1):
                point = np.einsum("mij,j->mi", f[:, :3, :3], np.asarray(p)) + f[:, :3, 3]
                assert np.linalg.norm(point, axis=1).max() + shape.radius <= m.extent_m + 1e-12

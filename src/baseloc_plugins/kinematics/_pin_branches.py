"""Every IK solution of a batch of targets: multi-start, deduplication and path continuation.

The solutions of each target live in ``k`` slots. Candidates come from damped Newton runs
(``_pin_newton``) and are *offered* to the slots: a candidate equal to a stored solution
(every joint within ``distinct_rad``; joints whose range spans a full turn compared
modulo 2 pi, the others directly) is a duplicate, the
others take their preferred slot when it is free (so a branch followed from a neighbour
keeps its slot index) or the first free one.

Sources of candidates
---------------------
* **seeds** given by the caller (e.g. the solutions at the previously evaluated base),
  preferring the slot of their column;
* **multi-start** from a fixed Halton set of start configurations within the joint limits
  (J. H. Halton, Numer. Math. 2, 1960), then a *closure*: every solution found, with one
  angle turned by pi, or negated, or (near a singularity) moved along the Jacobian's least
  singular direction, is a new start; repeated while that finds new solutions and slots
  are free (only where the multi-start found something new, and along a path only where
  an anchor holds fewer solutions than its neighbours). Both are deterministic;
* **continuation** along ``path_ordered`` targets: the solutions of a neighbour are starts
  for the next target, slot for slot (branch tracking).

Path-ordered targets
--------------------
1. seeds everywhere (one batch);
2. *anchors* every ``multistart_every`` targets (and the last) get a full multi-start when
   some slot is still free. Finite solution sets: all anchors at once, then each anchor's
   solutions are continued into both neighbouring anchors (a branch a multi-start missed is
   recovered), an anchor still holding fewer solutions than a neighbour gets the closure,
   and, without seeds, slots are renumbered in path order so that a branch keeps its
   slot. A continuum: anchors one after the other, each continued from the previous
   one before its own multi-start solutions fill the free slots, so that the sample
   follows the path;
3. the targets between anchors are filled by bisection: the midpoint of two solved targets
   is continued from both (left first), level by level; where the two neighbours hold a
   different number of solutions (a branch appears or vanishes in between; for a
   continuum: wherever a slot is free) and the midpoint has free slots, it gets its own
   multi-start.

Stretches shorter than ``multistart_every`` targets in which a branch appears and vanishes
again without touching a multi-started target can be missed; ``multistart_every = 1``
multi-starts every target.

Redundant chains (more joints than task dimensions) have a continuum of solutions: the
slots then hold a sample of it. Multi-start candidates are taken farthest-first from the
solutions held and only ``spacing_rad`` or more away from them; samples continued from a
neighbour are kept while they stay distinct, so that they track the path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from baseloc_core.types import BoolArray, FloatArray, IntArray
from baseloc_plugins.kinematics import _pin_newton as newton
from baseloc_plugins.kinematics._pin_chain import TWO_PI, SerialChain

VERIFY_TOL = 1e-9
"""A solution is valid when its tool position (metres) and orientation (radians) errors,
recomputed by forward kinematics, are at most this."""

_NEWTON_TOL = 1e-12  # stop iterating below this error (metres, radians)
_SEEDED = newton.Options(max_iter=25, lam0=1e-6, tol=_NEWTON_TOL, max_step=1.0)
_STARTS = newton.Options(max_iter=60, lam0=1e-2, tol=_NEWTON_TOL, max_step=1.0)
_TURN_ROUNDS = 2
_FAR_APART_RAD = 1.0  # neighbours' slots this different are followed both
_FOLD_RATIO = 0.05  # sigma_min / sigma_max below which a solution is near a fold
_FOLD_STEPS_RAD = (-1.4, -0.7, -0.35, 0.35, 0.7, 1.4)


@dataclass(frozen=True)
class BranchSettings:
    """How solutions are searched for (see ``PinocchioModel.Params``).

    Attributes
    ----------
    max_solutions:
        ``k``, slots per target.
    n_starts:
        Size of the multi-start set.
    multistart_every:
        Anchor spacing on path-ordered targets, in targets.
    distinct_rad:
        Solutions closer than this (largest joint difference, radians; metres for
        prismatic joints) are the same solution.
    spacing_rad:
        ``None`` for finite solution sets; for a continuum (redundant chains), the least
        distance of a multi-start solution from those held, chosen farthest-first.
    """

    max_solutions: int
    n_starts: int
    multistart_every: int
    distinct_rad: float
    spacing_rad: float | None


def halton(count: int, dims: int) -> FloatArray:
    """The first ``count`` points (after the origin) of the Halton sequence in [0, 1)^dims:
    coordinate ``d`` of point ``i`` is the radical inverse of ``i + 1`` in the d-th prime."""
    primes: list[int] = []
    candidate = 2
    while len(primes) < dims:
        if all(candidate % p for p in primes):
            primes.append(candidate)
        candidate += 1
    out = np.zeros((count, dims))
    for d, base in enumerate(primes):
        for i in range(count):
            f, r, k = 1.0, 0.0, i + 1
            while k:
                f /= base
                r += f * (k % base)
                k //= base
            out[i, d] = r
    return out


class _Table:
    """Solution slots of ``n`` targets: ``q`` ``(n, k, dof)``, ``occupied`` and ``fresh``
    (found in this call, not from the caller's seeds)."""

    def __init__(self, n: int, k: int, dof: int) -> None:
        self.q = np.full((n, k, dof), np.nan)
        self.occupied = np.zeros((n, k), dtype=bool)
        self.fresh = np.zeros((n, k), dtype=bool)

    def counts(self, idx: IntArray | slice = slice(None)) -> IntArray:
        return np.asarray(self.occupied[idx].sum(axis=-1), dtype=np.int64)


class BranchSolver:
    """Finds every solution (or a spread sample of them) of batches of IK targets."""

    def __init__(self, chain: SerialChain, pose: bool, settings: BranchSettings) -> None:
        self.chain = chain
        self.pose = pose
        self.settings = settings
        self.k = settings.max_solutions
        # starts span the limits, or one turn about their middle for full-turn joints
        mid = 0.5 * (chain.lower + chain.upper)
        lo = np.where(chain.wraps, mid - math.pi, chain.lower)
        hi = np.where(chain.wraps, mid + math.pi, chain.upper)
        self.starts = lo + halton(settings.n_starts, chain.dof) * (hi - lo)  # (S, dof)
        self.angle = chain.revolute
        # full-turn joints are compared modulo 2 pi; limited joints and lengths directly
        self._period = np.where(chain.wraps, TWO_PI, 0.0)

    # ------------------------------------------------------------------ public entry

    def solve(
        self,
        points: FloatArray,
        rotations: FloatArray | None,
        path_ordered: bool,
        seeds: FloatArray | None,
    ) -> tuple[FloatArray, BoolArray]:
        """Solutions ``(n, k, dof)`` and validity ``(n, k)`` of targets in frame A.

        ``points`` ``(n, 3)`` metres, ``rotations`` ``(n, 3, 3)`` or ``None``, ``seeds``
        ``(n, s, dof)`` radians (NaN rows ignored) or ``None``.
        """
        n = points.shape[0]
        cols = None if rotations is None else newton.unit_columns(rotations)
        targets = newton.Targets(np.ascontiguousarray(points.T), cols)
        table = _Table(n, self.k, self.chain.dof)
        if n == 0:
            return table.q, table.occupied
        all_idx = np.arange(n)
        if seeds is not None and seeds.shape[1]:
            s = seeds.shape[1]
            q, ok = self._run(targets, all_idx, seeds, seeded=True)
            pref = np.broadcast_to(np.where(np.arange(s) < self.k, np.arange(s), -1), (n, s))
            pref = np.ascontiguousarray(pref)
            self._offer(table, all_idx, q, ok, pref, fresh=False)
        if path_ordered and n > 2:
            self._path(table, targets, align=seeds is None)
        else:
            self._multistart(table, targets, all_idx[table.counts() < self.k])
        return table.q, table.occupied

    # ---------------------------------------------------------------- newton batches

    def _run(
        self, targets: newton.Targets, idx: IntArray, starts: FloatArray, seeded: bool
    ) -> tuple[FloatArray, BoolArray]:
        """Newton from ``starts`` ``(t, c, dof)`` towards targets ``idx`` ``(t,)``.

        Returns solutions ``(t, c, dof)`` (angles of full-turn joints taken nearest to the
        start when ``seeded``, else nearest to 0, inside the limits) and ``(t, c)`` validity.
        """
        t, c, dof = starts.shape
        flat = starts.reshape(t * c, dof)
        live = np.nonzero(~np.isnan(flat).any(axis=1))[0]
        q_out = np.full((t * c, dof), np.nan)
        ok_out = np.zeros(t * c, dtype=bool)
        if live.size:
            which = np.repeat(idx, c)[live]
            q0 = np.ascontiguousarray(flat[live].T)
            opts = _SEEDED if seeded else _STARTS
            res = newton.solve(self.chain, targets.take(which), q0, opts)
            ok = (res.position_error <= VERIFY_TOL) & (res.angle_error <= VERIFY_TOL)
            ref = q0 if seeded else np.zeros_like(q0)
            q_out[live] = self._representative(res.q, ref).T
            ok_out[live] = ok
        return q_out.reshape(t, c, dof), ok_out.reshape(t, c)

    def _representative(self, q: FloatArray, ref: FloatArray) -> FloatArray:
        """Angles of full-turn joints moved by multiples of 2 pi next to ``ref``, inside the
        limits (``q``, ``ref`` of shape ``(dof, m)``)."""
        wraps = self.chain.wraps
        if not wraps.any():
            return q
        lo, hi = self.chain.lower[:, None], self.chain.upper[:, None]
        near = ref + np.remainder(q - ref + math.pi, TWO_PI) - math.pi
        near = np.where(near > hi, near - TWO_PI, np.where(near < lo, near + TWO_PI, near))
        return np.where(wraps[:, None], near, q)

    def gap(self, a: FloatArray, b: FloatArray) -> FloatArray:
        """Largest joint difference of ``a`` and ``b`` (broadcast ``(..., dof)``), angles of
        full-turn joints modulo 2 pi; NaN where either is NaN."""
        d = a - b
        d -= self._period * np.rint(d / TWO_PI)
        return np.asarray(np.abs(d).max(axis=-1))

    # ------------------------------------------------------------------------- slots

    def _offer(
        self,
        table: _Table,
        idx: IntArray,
        cand: FloatArray,
        ok: BoolArray,
        pref: IntArray | None,
        fresh: bool,
        spaced: bool = False,
    ) -> None:
        """Store the new, distinct candidates ``(t, c, dof)`` of targets ``idx``.

        One slot per round and target: the first remaining valid candidate takes its
        preferred slot ``pref`` ``(t, c)`` if that is free, else the first free slot;
        candidates repeating it are dropped. ``spaced`` (a sample of a continuum): the
        candidate farthest from the solutions held goes first, and candidates closer than
        ``spacing_rad`` to a held one are dropped.
        """
        some = ok.any(axis=1)
        if not some.all():
            if not some.any():
                return
            idx, cand, ok = idx[some], cand[some], ok[some]
            pref = None if pref is None else pref[some]
        t, c, _ = cand.shape
        spacing = self.settings.spacing_rad
        spaced = spaced and spacing is not None
        tol = spacing if spaced and spacing is not None else self.settings.distinct_rad
        occ = table.occupied[idx]
        if pref is not None and c <= self.k and not occ.any() and (pref == np.arange(c)).all():
            # empty slots, one per candidate (seeds): drop repeats, keep the columns
            self._offer_columns(table, idx, cand, ok, fresh)
            return
        alive = ok.copy()
        dist = np.full((t, c), np.inf)
        if occ.any():
            with np.errstate(invalid="ignore"):
                gap_held = self.gap(cand[:, :, None, :], table.q[idx][:, None, :, :])
            alive &= ~((gap_held < tol) & occ[:, None, :]).any(axis=2)
            dist = np.where(occ[:, None, :], gap_held, np.inf).min(axis=2)
        for _ in range(self.k):
            rows = np.nonzero(alive.any(axis=1) & ~occ.all(axis=1))[0]
            if not rows.size:
                return
            score = np.where(alive[rows], dist[rows], -1.0) if spaced else alive[rows]
            pick = np.argmax(score, axis=1)
            free = ~occ[rows]
            slot = np.argmax(free, axis=1)
            if pref is not None:
                want = pref[rows, pick]
                use = (want >= 0) & free[np.arange(rows.size), np.maximum(want, 0)]
                slot = np.where(use, want, slot)
            chosen = cand[rows, pick]
            occ[rows, slot] = True
            target = idx[rows]
            table.q[target, slot] = chosen
            table.occupied[target, slot] = True
            table.fresh[target, slot] = fresh
            with np.errstate(invalid="ignore"):
                g = self.gap(cand[rows], chosen[:, None, :])
            alive[rows] &= ~(g < tol)
            alive[rows, pick] = False
            dist[rows] = np.fmin(dist[rows], g)

    # ------------------------------------------------------------------- multi-start

    def _candidates(self, targets: newton.Targets, idx: IntArray) -> tuple[FloatArray, BoolArray]:
        """Multi-start solutions ``(t, S, dof)`` of targets ``idx``."""
        starts = np.broadcast_to(self.starts, (idx.size, *self.starts.shape))
        return self._run(targets, idx, starts, seeded=False)

    def _offer_columns(
        self, table: _Table, idx: IntArray, cand: FloatArray, ok: BoolArray, fresh: bool
    ) -> None:
        c = cand.shape[1]
        later, first = np.nonzero(np.tri(c, c, -1, dtype=bool))  # pairs first < later
        with np.errstate(invalid="ignore"):
            same = self.gap(cand[:, later], cand[:, first]) < self.settings.distinct_rad
        # a repeat of an earlier valid candidate goes (chains of repeats all lead to one)
        repeat = np.zeros_like(ok)
        hit = same & ok[:, first]
        rows, pairs = np.nonzero(hit)
        repeat[rows, later[pairs]] = True
        keep = ok & ~repeat
        block = np.where(keep[:, :, None], cand, np.nan)
        table.q[idx, :c] = block
        table.occupied[idx, :c] = keep
        table.fresh[idx, :c] = keep & fresh

    def _offer_starts(self, table: _Table, idx: IntArray, q: FloatArray, ok: BoolArray) -> None:
        self._offer(table, idx, q, ok, None, fresh=True, spaced=True)

    def _moves(self, base: FloatArray) -> FloatArray:
        """Restarts ``(t, c, dof)`` around held solutions ``(t, k, dof)`` (NaN if empty).

        Every angle turned by pi, and mirrored (negated); and, at solutions near a
        singularity, steps along the Jacobian's least singular direction: the two branches
        that meet at a fold lie apart along it.
        """
        t, k, dof = base.shape
        turns = np.nonzero(self.angle)[0]
        moves: list[FloatArray] = [base.copy() for _ in range(2 * turns.size)]
        for i, j in enumerate(turns):
            moves[2 * i][:, :, j] += math.pi
            moves[2 * i + 1][:, :, j] *= -1.0
        if self.chain.dof <= (6 if self.pose else 3):
            flat = base.reshape(t * k, dof)
            held = ~np.isnan(flat).any(axis=1)
            direction = np.full_like(flat, np.nan)
            if held.any():
                qt = np.ascontiguousarray(flat[held].T)
                jac = self.chain.jacobian(*self.chain.screws(qt), self.pose).transpose(2, 0, 1)
                _, sv, vt = np.linalg.svd(jac)
                near = sv[:, -1] < _FOLD_RATIO * sv[:, 0]
                direction[np.nonzero(held)[0][near]] = vt[near, -1]
            along = direction.reshape(t, k, dof)
            moves += [base + a * along for a in _FOLD_STEPS_RAD]
        return np.concatenate(moves, axis=1)

    def _turn_closure(self, table: _Table, targets: newton.Targets, idx: IntArray) -> None:
        """Restart from moves around every held solution while slots stay free."""
        for _ in range(_TURN_ROUNDS):
            idx = idx[table.counts(idx) < self.k]
            if not idx.size:
                return
            before = table.counts(idx)
            q, ok = self._run(targets, idx, self._moves(table.q[idx]), seeded=False)
            self._offer_starts(table, idx, q, ok)
            idx = idx[table.counts(idx) > before]

    def _multistart(
        self, table: _Table, targets: newton.Targets, idx: IntArray, closure: bool = True
    ) -> None:
        """Multi-start, then (``closure``) the closure where it found something new (a
        target whose held solutions the multi-start only repeats is taken as complete).

        Path-ordered targets go without the closure: a branch one multi-start misses is
        carried in by continuation from the neighbouring targets that found it.
        """
        if not idx.size:
            return
        before = table.counts(idx)
        q, ok = self._candidates(targets, idx)
        self._offer_starts(table, idx, q, ok)
        if closure:
            self._turn_closure(table, targets, idx[table.counts(idx) > before])

    # -------------------------------------------------------------- path continuation

    def _continue(
        self, table: _Table, targets: newton.Targets, child: IntArray, parents: list[IntArray]
    ) -> tuple[FloatArray, BoolArray]:
        """Continue the solutions of ``parents`` (each ``(t,)``) into ``child``, slot for
        slot; a slot the first parent leaves empty, or holds far from the second parent's,
        is also taken from the second. A slot already held at the child is continued only
        when the parent found it in this call.

        Returns the continued solutions ``(t, c, dof)`` and validity ``(t, c)``, column
        ``j < k`` coming from the first parent's slot ``j``.
        """
        first = table.q[parents[0]]
        wanted = [~table.occupied[child] | table.fresh[parents[0]]]
        cands = [first]
        if len(parents) > 1:
            second = table.q[parents[1]].copy()
            with np.errstate(invalid="ignore"):
                second[self.gap(first, second) <= _FAR_APART_RAD] = np.nan
            cands.append(second)
            wanted.append(~table.occupied[child] | table.fresh[parents[1]])
        starts = np.concatenate(cands, axis=1)
        starts[~np.concatenate(wanted, axis=1)] = np.nan
        pref = np.tile(np.arange(self.k), (child.size, len(cands)))
        q, ok = self._run(targets, child, starts, seeded=True)
        self._offer(table, child, q, ok, pref, fresh=True)
        return q, ok

    def _walk_anchors(
        self, table: _Table, targets: newton.Targets, anchors: IntArray, need: IntArray
    ) -> None:
        """Anchors one after the other: continued from the previous anchor, then their own
        multi-start solutions (a redundant chain's sample then follows the path)."""
        q, ok = self._candidates(targets, need)
        pool = {int(a): (q[i : i + 1], ok[i : i + 1]) for i, a in enumerate(need)}
        for j, a in enumerate(anchors):
            here = np.array([a])
            if j:
                self._continue(table, targets, here, [anchors[j - 1 : j]])
            if int(a) in pool:
                self._offer_starts(table, here, *pool[int(a)])

    def _link_anchors(
        self, table: _Table, targets: newton.Targets, anchors: IntArray, need: IntArray, align: bool
    ) -> None:
        """Anchors all at once: multi-start, then continued into both neighbours, then
        (``align``) slots renumbered in path order so a branch keeps its slot."""
        self._multistart(table, targets, need, closure=False)
        q, ok = self._continue(table, targets, anchors[1:], [anchors[:-1]])
        self._continue(table, targets, anchors[:-1], [anchors[1:]])
        self._close_short_anchors(table, targets, anchors)
        if not align:
            return
        k, tol = self.k, self.settings.distinct_rad
        nxt = anchors[1:]
        with np.errstate(invalid="ignore"):
            g = self.gap(q[:, :, None, :], table.q[nxt][:, None, :, :])  # (J - 1, k, k)
        g = np.where(ok[:, :, None] & table.occupied[nxt][:, None, :], g, np.inf)
        land = np.where(g.min(axis=2) < tol, np.argmin(g, axis=2), -1).tolist()
        old_to_new = list(range(k))  # anchor 0 keeps its order
        for j, a in enumerate(nxt):
            new = [-1] * k
            for s, t in enumerate(land[j]):
                if t >= 0 and new[t] < 0 and old_to_new[s] not in new:
                    new[t] = old_to_new[s]
            rest = iter([slot for slot in range(k) if slot not in new])
            new = [x if x >= 0 else next(rest) for x in new]
            for arr in (table.q, table.occupied, table.fresh):
                arr[a, new] = arr[a].copy()
            old_to_new = new

    def _close_short_anchors(
        self, table: _Table, targets: newton.Targets, anchors: IntArray
    ) -> None:
        """Closure at anchors holding fewer solutions than a neighbouring anchor (both the
        multi-start and the continuation may have missed a branch there); what it finds is
        continued into the neighbours, and so on while anchors gain solutions."""
        for _ in range(len(anchors)):
            c = table.counts(anchors)
            fewer = np.zeros(c.size, dtype=bool)
            fewer[:-1] |= c[:-1] < c[1:]
            fewer[1:] |= c[1:] < c[:-1]
            short = fewer & (c < self.k)
            if not short.any():
                return
            pos = np.nonzero(short)[0]
            before = c[pos]
            self._turn_closure(table, targets, anchors[pos])
            pos = pos[table.counts(anchors[pos]) > before]
            if not pos.size:
                return
            for step in (-1, 1):
                side = pos[(pos + step >= 0) & (pos + step < anchors.size)]
                if side.size:
                    self._continue(table, targets, anchors[side + step], [anchors[side]])

    def _path(self, table: _Table, targets: newton.Targets, align: bool) -> None:
        if table.occupied.all():
            return
        n = table.q.shape[0]
        every = self.settings.multistart_every
        anchors = np.unique(np.r_[np.arange(0, n, every), n - 1])
        need = anchors[table.counts(anchors) < self.k]
        if need.size and self.settings.spacing_rad is not None:
            self._walk_anchors(table, targets, anchors, need)
        elif need.size:
            self._link_anchors(table, targets, anchors, need, align)
        left, right = anchors[:-1], anchors[1:]
        while left.size:
            inner = right - left > 1
            left, right = left[inner], right[inner]
            if not left.size:
                break
            mid = (left + right) // 2
            self._continue(table, targets, mid, [left, right])
            # a sample is refilled wherever it is short; a finite set where a branch may
            # begin or end between the two neighbours
            short = table.counts(mid) < self.k
            if self.settings.spacing_rad is None:
                short &= table.counts(left) != table.counts(right)
            self._multistart(table, targets, mid[short], closure=False)
            left, right = np.r_[left, mid], np.r_[mid, right]

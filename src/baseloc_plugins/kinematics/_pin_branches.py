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

Reach
-----
Targets outside the certified workspace spheres (``_pin_reach.Workspace``) provably have
no solution: they get no Newton run at all and count as complete.

Budgets
-------
Newton runs get ``_STARTS`` (60 iterations) for a full multi-start (and its closure off a
path), ``_SEEDED`` (25) from seeds and neighbours, ``_NEARBY`` (12) from those of the warm
case, ``_PROBE`` (20) for the shorter multi-starts along a path. Runs of different kinds
share one batch where they do not depend on each other: a batch costs about its longest
run, whatever its size.

Path-ordered targets
--------------------
1. seeds everywhere (one batch);
2. *anchors* every ``multistart_every`` targets (and the last) get a full multi-start when
   some slot is still free. Finite solution sets: all anchors at once, then each anchor's
   solutions are continued into both neighbouring anchors (a branch a multi-start missed is
   recovered), an anchor still holding fewer solutions than a neighbour gets the closure
   (probe budget), and, without seeds, slots are renumbered in path order so that a
   branch keeps its slot. A continuum: anchors one after the other, each continued from
   the previous one before its own multi-start solutions fill the free slots, so that the
   sample follows the path;
3. the targets between anchors are filled by bisection: the midpoint of two solved targets
   is continued from both (left first), level by level; where the two neighbours hold a
   different number of solutions (a branch appears or vanishes in between; for a
   continuum: wherever a slot is free) and the midpoint has free slots, it gets its own
   multi-start (finite sets: a probe, in the batch of the continuation).

Stretches shorter than ``multistart_every`` targets in which a branch appears and vanishes
again without touching a multi-started target can be missed; ``multistart_every = 1``
multi-starts every target.

Path-ordered targets with seeds (finite sets, the warm case)
------------------------------------------------------------
The seeds are taken as the complete result at a nearby base, so only what may have
changed is searched. The base moved as a rigid body, so every target moved with it, and
along the path the change this makes to a branch's solution is smooth:

1. first batch: the seeds of every ``_COARSE``-th target (all of them on paths of fewer
   than ``_SPLIT_TARGETS`` reachable targets); a *probe* (multi-start with the ``_PROBE``
   budget) at targets with no seed; and, at every target with fewer seeds than slots, the
   seeds of the nearest target on each side holding more, within a sweep's reach
   (``_SWEEP_M``, ``_SWEEP_TARGETS``; a boundary of a branch's region moves along the
   path with the base);
2. second batch: the other targets, each seed moved by the change Newton made to the same
   slot at the first batch's targets around it, interpolated (a cubic through four, in
   arc length): from there Newton needs about one step where it needs three or four from
   the seed; with it, a probe at the anchors holding fewer seeds than slots unless all
   their seeds came back near themselves;
3. a target whose seeds fail or jump (a solution more than ``_FAR_APART_RAD`` from its
   seed) and that then holds fewer solutions than a path neighbour takes all the
   neighbours' solutions in the first *sweep*, and is probed in the next if it still
   does; anchors among them are probed in the first. Every sweep continues the solutions
   found in the previous batch into the targets with free slots within its reach that
   the batch before did not try, until none is found. When more than a quarter of the
   seeded targets fail or jump, the seeds come from afar: the search of the previous
   section runs instead.

A branch that appears as the base moves (two solutions born at a fold) is so found where
it enters from a target that held it or where it reaches a probed target; a seed that no
longer converges leaves its slot free, to be refilled from the neighbours.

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
from baseloc_plugins.kinematics._pin_reach import Workspace

VERIFY_TOL = 1e-9
"""A solution is valid when its tool position (metres) and orientation (radians) errors,
recomputed by forward kinematics, are at most this."""

_NEWTON_TOL = 1e-12  # stop iterating below this error (metres, radians)
_SEEDED = newton.Options(max_iter=25, lam0=1e-6, tol=_NEWTON_TOL, max_step=1.0)
_NEARBY = newton.Options(max_iter=12, lam0=1e-6, tol=_NEWTON_TOL, max_step=1.0)
_STARTS = newton.Options(max_iter=60, lam0=1e-2, tol=_NEWTON_TOL, max_step=1.0)
_PROBE = newton.Options(max_iter=20, lam0=1e-2, tol=_NEWTON_TOL, max_step=1.0)
_TURN_ROUNDS = 2
_FAR_APART_RAD = 1.0  # neighbours' slots this different are followed both
_COARSE = 8  # warm case: seeds run first every this many targets, the others predicted
_SPLIT_TARGETS = 256  # ... on paths of at least this many reachable targets
_CHANGE_RAD = 0.5  # ... from changes of the seeds there up to this (radians, max joint)
_AGREE_RAD = 0.1  # ... when the two sides agree to this (radians, max joint)
_SWEEP_M = 0.02  # a sweep continues a solution this far along the path (metres) ...
_SWEEP_TARGETS = 32  # ... and at most this many targets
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


def _nearest(has: BoolArray) -> tuple[IntArray, IntArray]:
    """For every position of the last axis of ``has`` ``(..., n)``, the nearest position
    before it and the nearest after it where ``has`` holds: ``-1`` and ``n`` where none."""
    n = has.shape[-1]
    at = np.broadcast_to(np.arange(n), has.shape)
    before = np.maximum.accumulate(np.where(has, at, -1), axis=-1)
    after = np.flip(np.minimum.accumulate(np.flip(np.where(has, at, n), -1), axis=-1), -1)
    pad = (*has.shape[:-1], 1)
    left = np.concatenate([np.full(pad, -1), before[..., :-1]], axis=-1)
    right = np.concatenate([after[..., 1:], np.full(pad, n)], axis=-1)
    return left, right


class _Table:
    """Solution slots of ``n`` targets: ``q`` ``(n, k, dof)``, ``occupied`` and ``fresh``
    (found in this call, not from the caller's seeds), and ``capacity`` ``(n,)``: ``k``, or
    0 for a target proven out of reach."""

    def __init__(self, n: int, k: int, dof: int, reachable: BoolArray) -> None:
        self.q = np.full((n, k, dof), np.nan)
        self.occupied = np.zeros((n, k), dtype=bool)
        self.fresh = np.zeros((n, k), dtype=bool)
        self.capacity = np.where(reachable, k, 0)

    def counts(self, idx: IntArray | slice = slice(None)) -> IntArray:
        return np.asarray(self.occupied[idx].sum(axis=-1), dtype=np.int64)

    def short(self, idx: IntArray | slice = slice(None)) -> BoolArray:
        """Targets that may hold more solutions than they do."""
        return np.asarray(self.counts(idx) < self.capacity[idx])


class BranchSolver:
    """Finds every solution (or a spread sample of them) of batches of IK targets."""

    def __init__(
        self,
        chain: SerialChain,
        pose: bool,
        settings: BranchSettings,
        workspace: Workspace | None = None,
    ) -> None:
        self.chain = chain
        self.pose = pose
        self.settings = settings
        self.workspace = workspace
        self.k = settings.max_solutions
        # starts span the limits, or one turn about their middle for full-turn joints
        mid = 0.5 * (chain.lower + chain.upper)
        lo = np.where(chain.wraps, mid - math.pi, chain.lower)
        hi = np.where(chain.wraps, mid + math.pi, chain.upper)
        self.starts = lo + halton(settings.n_starts, chain.dof) * (hi - lo)  # (S, dof)
        self.angle = chain.revolute
        # full-turn joints are compared modulo 2 pi; limited joints and lengths directly
        self._period = np.where(chain.wraps, TWO_PI, 0.0)
        self._wraps = (bool(chain.wraps.all()), bool(chain.wraps.any()))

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
        reachable = np.ones(n, dtype=bool)
        if self.workspace is not None:
            reachable = self.workspace.may_reach(points, rotations if self.pose else None)
        table = _Table(n, self.k, self.chain.dof, reachable)
        if n == 0:
            return table.q, table.occupied
        live = np.nonzero(reachable)[0]
        if seeds is not None and not seeds.shape[1]:
            seeds = None
        finite = self.settings.spacing_rad is None
        if seeds is not None and path_ordered and finite and n > 2:
            self._warm(table, targets, seeds)
            return table.q, table.occupied
        if seeds is not None:
            q, ok = self._run(targets, live, seeds[live], seeded=True)
            self._offer(table, live, q, ok, self._seed_slots(live.size, seeds.shape[1]), False)
        if path_ordered and n > 2:
            self._path(table, targets, align=seeds is None)
        else:
            self._multistart(table, targets, live[table.short(live)])
        return table.q, table.occupied

    def _seed_slots(self, t: int, s: int) -> IntArray:
        """Preferred slots ``(t, s)`` of seed columns: their own index, ``-1`` beyond k."""
        pref = np.where(np.arange(s) < self.k, np.arange(s), -1)
        return np.ascontiguousarray(np.broadcast_to(pref, (t, s)))

    # ---------------------------------------------------------------- newton batches

    def _run(
        self, targets: newton.Targets, idx: IntArray, starts: FloatArray, seeded: bool
    ) -> tuple[FloatArray, BoolArray]:
        """Newton from ``starts`` ``(t, c, dof)`` towards targets ``idx`` ``(t,)``.

        Returns solutions ``(t, c, dof)`` (angles of full-turn joints taken nearest to the
        start when ``seeded``, else nearest to 0, inside the limits) and ``(t, c)`` validity.
        """
        return self._runs(targets, [(idx, starts, _SEEDED if seeded else _STARTS)])[0]

    def _runs(
        self,
        targets: newton.Targets,
        runs: list[tuple[IntArray, FloatArray, newton.Options]],
    ) -> list[tuple[FloatArray, BoolArray]]:
        """Several ``_run`` in one Newton batch: ``(idx, starts, options)`` each; seeded
        runs (``_SEEDED``, ``_NEARBY``) keep angles near their starts."""
        flats, lives, which, group, refs = [], [], [], [], []
        options = tuple(dict.fromkeys(o for _, _, o in runs))
        for idx, starts, opts in runs:
            t, c, dof = starts.shape
            flat = starts.reshape(t * c, dof)
            live = np.nonzero(~np.isnan(flat).any(axis=1))[0]
            flats.append(flat[live])
            lives.append(live)
            which.append(np.repeat(idx, c)[live])
            group.append(np.full(live.size, options.index(opts)))
            refs.append(np.full(live.size, opts in (_SEEDED, _NEARBY)))
        q0 = np.ascontiguousarray(np.concatenate(flats).T)
        solved = np.empty_like(q0)
        ok = np.zeros(q0.shape[1], dtype=bool)
        if q0.shape[1]:
            res = newton.solve(
                self.chain, targets.take(np.concatenate(which)), q0, options, np.concatenate(group)
            )
            ok = (res.position_error <= VERIFY_TOL) & (res.angle_error <= VERIFY_TOL)
            ref = np.where(np.concatenate(refs), q0, 0.0)
            solved = self._representative(res.q, ref)
        out, at = [], 0
        for (_, starts, _), live in zip(runs, lives, strict=True):
            t, c, dof = starts.shape
            q_out = np.full((t * c, dof), np.nan)
            ok_out = np.zeros(t * c, dtype=bool)
            q_out[live] = solved[:, at : at + live.size].T
            ok_out[live] = ok[at : at + live.size]
            at += live.size
            out.append((q_out.reshape(t, c, dof), ok_out.reshape(t, c)))
        return out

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
        every, some = self._wraps
        if every:
            turns = np.rint(d * (1.0 / TWO_PI))
            turns *= TWO_PI
            d -= turns
        elif some:
            d -= self._period * np.rint(d * (1.0 / TWO_PI))
        np.abs(d, out=d)
        out = d[..., 0].copy()
        for j in range(1, d.shape[-1]):  # faster than a max over the short last axis
            np.maximum(out, d[..., j], out=out)
        return out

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
        return self._run(targets, idx, self._halton(idx), seeded=False)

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
                jac = self.chain.jacobian(*self.chain.frames(qt), self.pose).transpose(2, 0, 1)
                _, sv, vt = np.linalg.svd(jac)
                near = sv[:, -1] < _FOLD_RATIO * sv[:, 0]
                direction[np.nonzero(held)[0][near]] = vt[near, -1]
            along = direction.reshape(t, k, dof)
            moves += [base + a * along for a in _FOLD_STEPS_RAD]
        return np.concatenate(moves, axis=1)

    def _turn_closure(
        self,
        table: _Table,
        targets: newton.Targets,
        idx: IntArray,
        opts: newton.Options = _STARTS,
    ) -> None:
        """Restart from moves around every held solution while slots stay free."""
        for _ in range(_TURN_ROUNDS):
            idx = idx[table.short(idx)]
            if not idx.size:
                return
            before = table.counts(idx)
            q, ok = self._runs(targets, [(idx, self._moves(table.q[idx]), opts)])[0]
            self._offer_starts(table, idx, q, ok)
            idx = idx[table.counts(idx) > before]

    def _multistart(
        self,
        table: _Table,
        targets: newton.Targets,
        idx: IntArray,
        closure: bool = True,
        opts: newton.Options = _STARTS,
    ) -> None:
        """Multi-start, then (``closure``) the closure where it found something new (a
        target whose held solutions the multi-start only repeats is taken as complete).

        Path-ordered targets go without the closure: a branch one multi-start misses is
        carried in by continuation from the neighbouring targets that found it.
        """
        if not idx.size:
            return
        before = table.counts(idx)
        q, ok = self._runs(targets, [(idx, self._halton(idx), opts)])[0]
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
        starts, pref = self._continuation(table, child, parents)
        q, ok = self._run(targets, child, starts, seeded=True)
        self._offer(table, child, q, ok, pref, fresh=True)
        return q, ok

    def _continuation(
        self, table: _Table, child: IntArray, parents: list[IntArray]
    ) -> tuple[FloatArray, IntArray]:
        """The starts ``(t, c, dof)`` and preferred slots of ``_continue``."""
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
        starts[table.capacity[child] == 0] = np.nan
        return starts, np.tile(np.arange(self.k), (child.size, len(cands)))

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
            short = fewer & (c < table.capacity[anchors])
            if not short.any():
                return
            pos = np.nonzero(short)[0]
            before = c[pos]
            self._turn_closure(table, targets, anchors[pos], _PROBE)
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
        need = anchors[table.short(anchors)]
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
            if self.settings.spacing_rad is None:
                self._bisect(table, targets, left, mid, right)
            else:  # a sample is refilled wherever it is short
                self._continue(table, targets, mid, [left, right])
                self._multistart(table, targets, mid[table.short(mid)], closure=False)
            left, right = np.r_[left, mid], np.r_[mid, right]

    def _bisect(
        self, table: _Table, targets: newton.Targets, left: IntArray, mid: IntArray, right: IntArray
    ) -> None:
        """Midpoints of a finite set: continued from both neighbours and, where these hold
        different numbers of solutions (a branch begins or ends in between), probed, in
        one batch; the probe is offered where the continuation left slots free."""
        starts, pref = self._continuation(table, mid, [left, right])
        probe = mid[(table.counts(left) != table.counts(right)) & (table.capacity[mid] > 0)]
        (q, ok), (qp, okp) = self._runs(
            targets, [(mid, starts, _SEEDED), (probe, self._halton(probe), _PROBE)]
        )
        self._offer(table, mid, q, ok, pref, fresh=True)
        short = table.short(probe)
        self._offer_starts(table, probe[short], qp[short], okp[short])

    # --------------------------------------------------------------------- warm case

    def _warm(self, table: _Table, targets: newton.Targets, seeds: FloatArray) -> None:
        """Path-ordered targets of a finite set, with the solutions at a nearby base as
        seeds (see the module docstring): two batches, the seeds of every ``_COARSE``-th
        target first, then the others from predicted starts; then sweeps while they find
        something. When many seeds fail or jump, they came from afar and the full path
        search runs instead."""
        n, s, _ = seeds.shape
        k = self.k
        live = np.nonzero(table.capacity > 0)[0]
        given = np.asarray(~np.isnan(seeds[live]).any(axis=2))
        held = given.sum(axis=1)
        anchor = np.zeros(n, dtype=bool)
        anchor[np.r_[np.arange(0, n, self.settings.multistart_every), n - 1]] = True
        short, unseeded = live[held < k], live[held == 0]
        seeded = np.asarray(~np.isnan(seeds).any(axis=2))
        richer = self._richer(targets, seeded.sum(axis=1), short)
        coarse = np.asarray(live % _COARSE == 0)
        coarse[:1] = coarse[-1:] = True
        if live.size < _SPLIT_TARGETS:  # a second batch would cost more than it saves
            coarse[:] = True
        first = live[coarse]
        (qa, oka), (qp, okp), (qc, okc) = self._runs(
            targets,
            [
                (first, seeds[first], _NEARBY),
                (unseeded, self._halton(unseeded), _PROBE),
                (short, self._from_neighbours(seeds, seeded, short, richer), _NEARBY),
            ],
        )
        # anchors with free slots are probed unless every seed came back near itself
        with np.errstate(invalid="ignore"):
            back = np.asarray(oka & (self.gap(qa, seeds[first]) <= _FAR_APART_RAD))
        doubt = anchor[first] & (held[coarse] < k) & (held[coarse] > 0)
        doubt &= ~(back | ~given[coarse]).all(axis=1)
        doubtful, fine = first[doubt], live[~coarse]
        starts = self._predicted(targets, seeds, first, qa, oka, fine) if fine.size else seeds[fine]
        (qd, okd), (qb, okb) = self._runs(
            targets, [(doubtful, self._halton(doubtful), _PROBE), (fine, starts, _NEARBY)]
        )
        q = np.empty((live.size, s, seeds.shape[2]))
        ok = np.empty((live.size, s), dtype=bool)
        q[coarse], ok[coarse], q[~coarse], ok[~coarse] = qa, oka, qb, okb
        self._offer(table, live, q, ok, self._seed_slots(live.size, s), fresh=False)
        with np.errstate(invalid="ignore"):
            near = np.asarray(ok & (self.gap(q, seeds[live]) <= _FAR_APART_RAD))
        off = (given & ~near).any(axis=1)
        if 4 * int(off.sum()) > int((held > 0).sum()):
            self._path(table, targets, align=False)
            return
        self._offer(table, short, qc, okc, self._neighbour_slots(short.size), fresh=True)
        self._offer_starts(table, unseeded, qp, okp)
        self._offer_starts(table, doubtful, qd, okd)
        jumped = live[off]
        pull = jumped[self._fewer_than_neighbours(table, jumped)]
        new, probe = table.fresh.copy(), jumped[anchor[jumped] & table.short(jumped)]
        tried = np.zeros(n, dtype=bool)
        tried[short[(richer[0] >= 0) | (richer[1] >= 0)]] = True
        for _ in range(n):
            new, tried = self._sweep(table, targets, new, tried, pull, probe)
            probe = pull[self._fewer_than_neighbours(table, pull)]
            pull = pull[:0]
            if not new.any() and not probe.size:
                return

    def _predicted(
        self,
        targets: newton.Targets,
        seeds: FloatArray,
        done: IntArray,
        q: FloatArray,
        ok: BoolArray,
        idx: IntArray,
    ) -> FloatArray:
        """Starts ``(t, s, dof)`` for the targets ``idx`` from their ``seeds`` ``(n, s, dof)``,
        moved by the change Newton made to the same slot's seeds at the targets ``done``
        (sorted; solutions ``q`` ``(d, s, dof)``, ``ok`` ``(d, s)``), interpolated along
        the path.

        The base moved as a rigid body, so every target did, and along a branch the change
        of the solution is a smooth function of the arc length: the cubic through the
        changes at the two ``done`` targets before and the two after (Lagrange's form) is
        off by the fourth power of their spacing, and Newton converges from there in about
        one step where it needs three or four from the seed. Near the ends of the path the
        line through the nearest two is used; a slot whose changes are missing, larger
        than ``_CHANGE_RAD`` or farther apart than ``_AGREE_RAD`` keeps its plain seed.
        """
        d = done.size
        change = q - seeds[done]
        with np.errstate(invalid="ignore"):
            bad = ~ok | ~(np.abs(change).max(axis=2) <= _CHANGE_RAD)
        change[bad] = 0.0
        # the four done targets around each interval between two of them, and their spread
        right = np.arange(1, d)
        around = np.stack([right - 2, right - 1, right, right + 1]).clip(0, d - 1)
        cubic = (right >= 2) & (right <= d - 2)
        spread = np.zeros((d - 1, change.shape[1]))
        for i in range(4):
            apart = np.abs(change[around[i]] - change[around[1]]).max(axis=2)
            apart[bad[around[i]] | bad[around[1]]] = np.inf
            if i in (0, 3):
                apart[~cubic] = 0.0
            np.maximum(spread, apart, out=spread)
        # Lagrange weights at each target, in arc length along the path
        step = np.sqrt((np.diff(targets.points, axis=1) ** 2).sum(axis=0))
        arc = np.r_[0.0, np.cumsum(step)]
        interval = np.searchsorted(done, idx).clip(1, d - 1) - 1
        pick = around[:, interval]  # (4, t)
        four = cubic[interval]
        at, xs = arc[idx], arc[done[pick]]
        weights = np.ones((4, idx.size))
        with np.errstate(divide="ignore", invalid="ignore"):
            for i in range(4):
                for j in range(4):
                    if j != i:
                        weights[i] *= (at - xs[j]) / (xs[i] - xs[j])
            line = (at - xs[1]) / (xs[2] - xs[1])  # the line through the middle two
        four &= np.isfinite(weights).all(axis=0)
        weights[:, ~four] = 0.0
        weights[1, ~four], weights[2, ~four] = 1.0 - line[~four], line[~four]
        weights[:, ~np.isfinite(line)] = 0.0
        moved = weights[0][:, None, None] * change[pick[0]]
        for i in range(1, 4):
            moved += weights[i][:, None, None] * change[pick[i]]
        moved[~(spread[interval] <= _AGREE_RAD)] = 0.0
        return np.asarray(seeds[idx] + moved)

    def _halton(self, idx: IntArray) -> FloatArray:
        """The multi-start set for each of the targets ``idx``: ``(t, S, dof)``."""
        return np.broadcast_to(self.starts, (idx.size, *self.starts.shape))

    def _from_neighbours(
        self,
        q: FloatArray,
        use: BoolArray,
        child: IntArray,
        sources: tuple[IntArray, IntArray] | None = None,
    ) -> FloatArray:
        """Starts ``(t, 2k, dof)`` for targets ``child`` from the slots ``use`` ``(n, k)`` of
        ``q`` ``(n, k, dof)`` at two source targets each: ``sources`` ``(t,)`` each (``-1``
        for none), by default the previous and the next target (at the ends, the one
        neighbour); the second one's slot only where it differs from the first one's."""
        n = q.shape[0]
        if sources is None:
            sources = (
                np.where(child > 0, child - 1, child + 1),
                np.where(child < n - 1, child + 1, child - 1),
            )
        first, second = (
            np.where((use[src] & (src >= 0)[:, None])[..., None], q[src], np.nan) for src in sources
        )
        with np.errstate(invalid="ignore"):
            held = np.where((sources[0] >= 0)[:, None, None], q[sources[0]], np.nan)
            second[self.gap(held, second) <= _FAR_APART_RAD] = np.nan
        return np.concatenate([first, second], axis=1)

    def _sources(self, targets: newton.Targets, has: BoolArray) -> tuple[IntArray, IntArray]:
        """For every target, the nearest target before and the nearest after it (path
        order) where ``has`` ``(n,)``, within a sweep's reach; ``-1`` where none."""
        left, right = _nearest(has)
        at = np.arange(has.size)
        return self._within_reach(targets, left, at), self._within_reach(targets, right, at)

    def _richer(
        self, targets: newton.Targets, count: IntArray, child: IntArray
    ) -> tuple[IntArray, IntArray]:
        """For each of the targets ``child`` (each holding fewer than k), the nearest
        target before and the nearest after it holding more than it by ``count`` ``(n,)``,
        within a sweep's reach; ``-1`` where none."""
        left, right = _nearest(count[None, :] > np.arange(self.k)[:, None])  # (k, n)
        c = count[child]
        return (
            self._within_reach(targets, left[c, child], child),
            self._within_reach(targets, right[c, child], child),
        )

    @staticmethod
    def _within_reach(targets: newton.Targets, src: IntArray, at: IntArray) -> IntArray:
        """``src`` where it is a target (``0 <= src < n``) next to ``at`` or within
        ``_SWEEP_M`` and ``_SWEEP_TARGETS`` targets of it, else ``-1``."""
        n = targets.points.shape[1]
        some = (src >= 0) & (src < n)
        there = np.where(some, src, at)
        d = targets.points[:, there] - targets.points[:, at]
        steps = np.abs(there - at)
        close = ((d * d).sum(axis=0) <= _SWEEP_M**2) & (steps <= _SWEEP_TARGETS)
        return np.where(some & ((steps == 1) | close), src, -1)

    def _fewer_than_neighbours(self, table: _Table, idx: IntArray) -> BoolArray:
        """Targets ``idx`` holding fewer solutions than a path neighbour and than their
        capacity."""
        n, c = table.q.shape[0], table.counts()
        most = np.maximum(c[np.maximum(idx - 1, 0)], c[np.minimum(idx + 1, n - 1)])
        return np.asarray((c[idx] < most) & table.short(idx))

    def _neighbour_slots(self, t: int) -> IntArray:
        return np.tile(np.r_[np.arange(self.k), np.arange(self.k)], (t, 1))

    def _sweep(
        self,
        table: _Table,
        targets: newton.Targets,
        new: BoolArray,
        tried: BoolArray,
        pull: IntArray,
        probe: IntArray,
    ) -> tuple[BoolArray, BoolArray]:
        """Continue the ``new`` ``(n, k)`` solutions into the targets with free slots up to
        ``_SWEEP_M`` along the path but for those ``tried`` ``(n,)`` by the sweep before
        (each preferring its slot: slots need not follow the path when the seeds come from
        afar); the targets ``pull`` take every solution of their neighbours, and ``probe``
        get a probe, in the same batch. Returns the solutions this found and the targets
        it tried."""
        n = new.shape[0]
        left, right = self._sources(targets, np.asarray(new.any(axis=1)))
        left[pull] = np.where(pull > 0, pull - 1, -1)
        right[pull] = np.where(pull < n - 1, pull + 1, -1)
        near = ((left >= 0) | (right >= 0)) & ~tried
        near[pull] = True
        child = np.nonzero(near & table.short())[0]
        probe = probe[table.short(probe)]
        near[:] = False
        near[child] = True
        if not child.size and not probe.size:
            return np.zeros_like(new), near
        use = new.copy()
        around = np.r_[pull - 1, pull + 1].clip(0, n - 1)
        use[around] |= table.occupied[around]
        before = table.occupied.copy()
        starts = self._from_neighbours(table.q, use, child, (left[child], right[child]))
        (q, ok), (qp, okp) = self._runs(
            targets, [(child, starts, _NEARBY), (probe, self._halton(probe), _PROBE)]
        )
        self._offer(table, child, q, ok, self._neighbour_slots(child.size), fresh=True)
        self._offer_starts(table, probe, qp, okp)
        return table.occupied & ~before, near

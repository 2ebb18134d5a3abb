"""B shielded copies of one map stepped with one compiled filter call: :class:`BatchShield`.

The batched TorchRL env (:mod:`mlccst_env.torchrl`) holds B :class:`~.shield.MLCCSTShield`
copies of the same map. Instead of B filter calls, :meth:`BatchShield.step` filters all B
nominal commands in one call of :func:`mlccst_env.kernels.filter_batch` (the fast path of
``MLCCSTFilter``, ``shield/fast.py``, once per copy inside compiled code), applies each copy's
certified command with the env's own ``advance`` and writes the shield's flat infos for all
copies as arrays. A copy whose call leaves the common case (an unsafe state, recovery rows, a
QP daqp does not solve, a re-plan, ...) takes its wrapper's ordinary ``step_array`` for that
step, so every copy's answers are the ones its own wrapper would give, bit for bit.

Not kept on the compiled path (to keep B small objects per step out of the loop): the
wrappers' ``last_report`` is None after a compiled step (the infos carry its figures, and
:attr:`BatchShield.shield_infos` the last ones of every copy). With the compiled advance
(:class:`~mlccst_env.envs.batch.BatchAdvance`) the rest of each wrapper's state (``stats``,
``last_nominal`` / ``last_applied``, the filter's call count, warm start and ``fixed`` tree,
the tree the env shows) is kept in arrays and written to the wrapper by :meth:`BatchShield.
sync`, which the batched env calls before anything reads a copy by itself (as it syncs the
advance).

Used only where it is exact: a filter with a fast path (single-integrator or unicycle bodies,
``shield/fast.py``), the same method, knobs, dynamics and subgroups in every copy. Unicycle
copies are filtered on their bodies with their headings, computed for every copy in one call
each (the kernels the filter's Python path calls). All copies are filtered in one call: copies that
share one map (the same obstacles, workspace and samples) with its one set-up, copies on maps
of their own (a new generated map per episode, ``scenario="random"``) each with its own
filter's set-up, stacked on a map axis (:func:`mlccst_env.kernels.fused_filter.
stack_filters`; checked when built and again whenever a copy's wrapper builds a new filter,
:meth:`BatchShield.applies`, which replaces that copy's row).
"""

from __future__ import annotations

import numpy as np

from .. import kernels as K
from ..envs.batch import behind_copies
from ..kernels.fused_filter import FILTER_ARGS, FILTER_LAYOUT, stack_filters
from ..kernels.map_stack import copy_rows
from ..metrics import is_collision
from ..shield.fast import FastPath
from ..shield.report import INFO_KEYS, STATUSES, neutral_info

__all__ = ["BatchShield"]

_ROW = {k: r for r, k in enumerate(INFO_KEYS)}


def _same_filter(a, b) -> bool:
    """The two filters may be batched: the same method, knobs, limits and subgroups (their
    maps may differ)."""
    return (a.method == b.method and a.params == b.params and a.limits == b.limits
            and a.dynamics == b.dynamics
            and np.array_equal(a.groups, b.groups) and np.array_equal(a._sizes, b._sizes))


def _same_map(a, b) -> bool:
    """The two filters would build the same fast-path arguments."""
    if not _same_filter(a, b):
        return False
    sa, sb = a.setup, b.setup
    if not np.array_equal(sa.samples, sb.samples):
        return False
    wa, wb = sa.workspace, sb.workspace
    if (wa is None) != (wb is None) or (wa is not None and not np.array_equal(wa, wb)):
        return False
    return all(np.array_equal(x, y) for x, y in zip(sa.kernel_obstacles, sb.kernel_obstacles,
                                                     strict=True))


class BatchShield:
    """The compiled filter step of B shielded copies (module docstring); build it with
    :meth:`build` (None where it does not apply)."""

    def __init__(self, copies: list, fast: FastPath):
        self.copies = copies
        self._bases = [c.unwrapped for c in copies]  # the wrappers wrap the env directly
        self.fast = fast
        self._filters = [c.filter for c in copies]
        self._valid = True
        #: the filters' set-ups stacked for the kernel: one map, or one per copy
        self._stack = stack_filters([fast.args])
        self._mi = np.zeros(len(copies), dtype=np.int64)  # the set-up row of each copy
        #: copy-steps the compiled call handed to their wrapper's Python step, by reason
        #: (``kernels.SLOW_REASONS``), over every map the copies played
        self.slow_calls: dict[str, int] = {}
        ref = copies[0].filter
        self.method = ref.method
        self.n = ref.n
        self.groups = ref.groups
        self.sizes = ref._sizes
        b = len(copies)
        self._no_dirs = np.zeros((b, 0, 2))
        #: the copies' projection distance (unicycles), or None (single integrators)
        self._look_ahead = (ref.dynamics.projection_distance
                            if ref.dynamics.projection_distance > 0 else None)
        self._trees = np.full((b, max(self.n - 1, 0), 2), -1, dtype=np.int64)
        self._counts = np.zeros(b, dtype=np.int64)
        self._fixed = np.zeros(b, dtype=np.int64)
        #: the shield's flat infos (:data:`INFO_KEYS`, B, N) of every copy's last step
        self.shield_infos = np.empty((len(INFO_KEYS), b, self.n))
        for k in range(b):
            self.reset_infos(k)
        self._per_map(self._filters)
        #: the copies whose wrapper is behind the arrays (compiled steps not synced)
        self.behind = np.zeros(b, dtype=bool)
        #: the last compiled step's (u, u_hat, trees, counts): what a copy behind shows
        self._last: tuple = ()
        #: per copy, the stats and filter calls of the compiled steps not synced yet
        #: (steps, intervened, backtracks, collisions, disconnections; status counts)
        self._tally = np.zeros((b, 5), dtype=np.int64)
        self._status_tally = np.zeros((b, len(STATUSES)), dtype=np.int64)
        for k in range(b):
            self.refresh_fixed(k)

    @property
    def setups(self):
        """The filters' set-ups as the kernel takes them (a
        :class:`~mlccst_env.kernels.map_stack.MapStack` of one map or one per copy)."""
        return self._stack

    @property
    def per_copy(self) -> bool:
        """Whether the copies play maps of their own (a set-up row per copy)."""
        return self._stack.count > 1

    @classmethod
    def build(cls, copies: list) -> BatchShield | None:
        """The batch step of ``copies`` (MLCCSTShield wrappers directly over the env), or None
        unless every copy has a compiled fast path and they may be batched (module
        docstring)."""
        if not copies or not all(hasattr(c, "filter") and c.env is c.unwrapped
                                 for c in copies):
            return None
        ref = copies[0].filter
        if ref.fast_path is None or any(c.filter.fast_path is None
                                        or not _same_filter(ref, c.filter) for c in copies):
            return None
        return cls(copies, ref.fast_path)

    def _per_map(self, filters: list, changed: list[int] | None = None) -> None:
        """One set-up row for all copies when they share one map, else one per copy (only
        the ``changed`` copies' rows rebuilt when the stack already has one per copy)."""
        shared = all(_same_map(filters[0], f) for f in filters[1:])
        self._stack, self._mi, _ = copy_rows(
            self._stack, FILTER_LAYOUT,
            lambda k: dict(zip(FILTER_ARGS, filters[k].fast_path.args, strict=True)),
            len(filters), shared, changed)

    def applies(self) -> bool:
        """Whether the compiled step still applies: a wrapper that built a new filter (a new
        map at reset, ``scenario="random"``) is checked once against the reference; while
        they cannot be batched, :meth:`step` must not be used (the caller steps each copy
        itself)."""
        filters = [c.filter for c in self.copies]
        changed = [k for k, (f, g) in enumerate(zip(filters, self._filters, strict=True))
                   if f is not g]
        if changed:
            was_valid = self._valid
            self._filters = filters
            ref = filters[0]
            self._valid = ref.fast_path is not None and all(
                f.fast_path is not None and _same_filter(ref, f) for f in filters)
            if self._valid:
                # after a spell that could not be batched, copies may have changed filters
                # unseen: every row is rebuilt
                self._per_map(filters, changed if was_valid else None)
                self.fast = ref.fast_path
        return self._valid

    def reset_infos(self, k: int) -> None:
        """Copy k was reset: its shield infos are the neutral ones (and its ``fixed`` tree
        none)."""
        for key, v in neutral_info().items():
            self.shield_infos[_ROW[key], k] = v
        self.refresh_fixed(k)

    def refresh_fixed(self, k: int) -> None:
        """Take copy k's stored ``fixed`` tree (the kernel's input) from its filter (after
        a reset or a step in Python)."""
        if self.method != "fixed":
            return
        tree = self.copies[k].filter._fixed_tree
        self._fixed[k] = tree is not None
        if tree is not None:
            self._counts[k] = len(tree)
            self._trees[k, :len(tree)] = tree

    def sync(self, k: int | None = None) -> None:
        """Write the compiled steps' state of copy k (every copy's: None) into its wrapper,
        filter and env, if behind: what :meth:`step` without an advance writes every step."""
        ks = behind_copies(self.behind, k)
        if not ks:
            return
        u, u_hat, trees, counts = self._last
        for k in ks:
            c, base = self.copies[k], self._bases[k]
            filt = c.filter
            steps, intervened, backs, hits, cuts = self._tally[k].tolist()
            filt.calls += steps
            filt._last_u = u[k].ravel().copy()
            tree = trees[k, :counts[k]].copy()
            if self.method == "fixed" and filt._fixed_tree is None:
                filt._fixed_tree = tree.copy()
            c.last_report, c.last_nominal, c.last_applied = None, u_hat[k], u[k]
            base.enforced_edges = tree
            if base.obs_layout.correction:
                base.shield_correction = u[k] - u_hat[k]
            st = c.stats
            st.steps += steps
            st.intervened += intervened
            st.backtracks += backs
            st.collisions += hits
            st.disconnections += cuts
            for code in np.flatnonzero(self._status_tally[k]).tolist():
                name = STATUSES[code]
                st.status_counts[name] = (st.status_counts.get(name, 0)
                                          + int(self._status_tally[k, code]))
            self._tally[k] = 0
            self._status_tally[k] = 0
            self.behind[k] = False

    def step(self, u_hat: np.ndarray, advance=None):
        """Filter and apply the validated nominal commands ``u_hat`` (B, N, 2) m/s: returns
        ``(obs list, rewards (B, N), truncated (B,) bool, reports)`` with ``reports[k]`` the
        :class:`~mlccst_env.shield.ShieldReport` of a copy that took the Python path, else
        None (its figures are in :attr:`shield_infos`). ``advance``: the copies' compiled
        advance (:class:`~mlccst_env.envs.batch.BatchAdvance`, applying), which then steps
        every copy the filter kept on its compiled path in one call (its ``obs``, ``rew``,
        ``info`` rows hold their results; the returned lists hold the rest)."""
        copies, bases = self.copies, self._bases
        b = len(copies)
        if advance is not None:
            advance.check_can_step()
            x, th = advance.x, advance.th
        else:
            self.sync()
            x = np.empty((b, self.n, 2))
            th = np.empty((b, self.n))
            for k, base in enumerate(bases):
                base.check_can_step()
                x[k] = base.world.positions
                th[k] = base.world.headings
        code, u, status, back, trees, counts, broken, dev, corrected, spans = \
            self._filter(x, th, u_hat)
        obs: list = [None] * b
        rew = np.empty((b, self.n))
        trunc = np.zeros(b, dtype=bool)
        reports: list = [None] * b
        fast = code == 0
        fixed = self.method == "fixed"
        for k in np.flatnonzero(~fast).tolist():
            reason = K.SLOW_REASONS[int(code[k])]
            self.slow_calls[reason] = self.slow_calls.get(reason, 0) + 1
            self.sync(k)
            if advance is not None:
                advance.sync(k)
            obs[k], rew[k], trunc[k], reports[k] = copies[k].step_array(u_hat[k])
            if advance is not None:
                advance.load(k)
            self.refresh_fixed(k)
        if advance is not None:
            self._advance(advance, fast, u, u_hat, status, back, trees, counts, dev,
                          corrected)
        for k, (c, base, fk, nk) in enumerate(zip(copies, bases, fast.tolist(),
                                                   counts.tolist(), strict=True)):
            if not fk or advance is not None:
                continue
            filt, uk, hk = c.filter, u[k], u_hat[k]
            filt.calls += 1
            filt._last_u = uk.ravel().copy()
            tree = trees[k, :nk]
            if fixed and filt._fixed_tree is None:
                filt._fixed_tree = tree.copy()
                self.refresh_fixed(k)
            c.last_report, c.last_nominal, c.last_applied = None, hk, uk
            base.enforced_edges = tree
            if base.obs_layout.correction:
                base.shield_correction = uk - hk
            obs[k], r, trunc[k] = base.advance(uk)
            if c.correction_penalty or c.intervention_penalty:
                r = r - ((c.correction_penalty / c.limits.u_max**2) * dev[k]
                         + c.intervention_penalty * corrected[k])
            rew[k] = r
            conn = base.world.connectivity()
            collided = is_collision(conn.min_robot_distance, conn.min_obstacle_distance,
                                    c.limits)
            disconnected = not (conn.connected and all(conn.subgroup_connected))
            c.stats.add_figures(STATUSES[int(status[k])], bool(corrected[k].any()), False, 0,
                                int(back[k]), collided, disconnected)
        self._write_infos(fast, status, back, counts, broken, dev, corrected, spans)
        for k in np.flatnonzero(~fast).tolist():
            self.record(k, reports[k])
            u[k] = copies[k].last_applied
        #: every copy's applied command (B, N, 2) m/s of the last step
        self.applied = u
        return obs, rew, trunc, reports

    def _advance(self, advance, fast, u, u_hat, status, back, trees, counts, dev,
                 corrected) -> None:
        """Step the copies the filter kept on its compiled path (``fast``) with the compiled
        advance and keep their wrappers' state in the arrays (:meth:`sync` writes it)."""
        if not fast.any():
            return
        if self.method == "fixed":  # the tree of a copy's first step is its stored one
            new = fast & (self._fixed == 0)
            self._trees[new], self._counts[new], self._fixed[new] = trees[new], counts[new], 1
        advance.advance(u, fast, u_hat, trees, counts, dev, corrected)
        info = advance.info
        disconnected = (info[0, :, 0] < 0.5) | (info[2, :, 0] < 0.5)
        tally = self._tally  # steps, intervened, backtracks, collisions, disconnections
        tally[:, 0] += fast
        tally[:, 1] += fast & corrected.any(axis=1)
        tally[:, 2] += np.where(fast, back, 0)
        tally[:, 3] += fast & advance.collided
        tally[:, 4] += fast & disconnected
        idx = np.flatnonzero(fast)
        self._status_tally[idx, status[idx]] += 1
        self._last = (u, u_hat, trees, counts)
        self.behind |= fast

    def _filter(self, x: np.ndarray, th: np.ndarray, u_hat: np.ndarray) -> tuple:
        """The outputs of :func:`mlccst_env.kernels.filter_batch` for every copy at points
        ``x`` (B, N, 2) with headings ``th`` (B, N), each on its map's set-up row."""
        a, lens = self._stack.arrays, self._stack.lengths
        dirs = self._no_dirs
        if self._look_ahead is not None:  # unicycles: filtered on their bodies
            shape = x.shape
            flat = th.reshape(-1)
            x = K.body_centers(x.reshape(-1, 2), flat, self._look_ahead).reshape(shape)
            dirs = K.heading_dirs(flat).reshape(shape)
        return K.filter_batch(x, u_hat, dirs, self.groups, self.sizes, self._trees,
                              self._counts, self._fixed, self._mi, a["obs"], lens["obs"],
                              a["sgrid"], lens["sgrid"], *(a[k] for k in FILTER_ARGS[2:]))

    def record(self, k: int, rep) -> None:
        """Copy k's step was filtered by its wrapper (report ``rep``): keep its infos."""
        for key, v in rep.robot_info_arrays(self.groups).items():
            self.shield_infos[_ROW[key], k] = v

    def _write_infos(self, fast, status, back, counts, broken, dev, corrected, spans) -> None:
        """The flat shield infos of the copies that took the compiled path, all at once."""
        out = self.shield_infos
        if fast.all():  # every copy (the common case): whole rows, no gather
            idx: np.ndarray | slice = slice(None)
        else:
            idx = np.flatnonzero(fast)
            if len(idx) == 0:
                return
        n = self.n

        def put(key, v):
            out[_ROW[key], idx] = v

        put("shield_status", status[idx, None])
        put("shield_intervened", corrected[idx].any(axis=1)[:, None])
        put("shield_corrected", corrected[idx])
        put("shield_fallback", False)
        put("shield_unsafe", False)
        put("shield_deviation", dev[idx])
        put("shield_spans_team", (counts[idx] == n - 1)[:, None])
        put("shield_spans_subgroup", spans[idx][:, self.groups])
        put("shield_backtracks", back[idx, None])
        put("shield_num_edges", counts[idx, None])
        put("shield_num_broken_edges", broken[idx, None])
        put("shield_solver_failures", 0)

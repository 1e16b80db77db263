"""State of one diagnosis run and its cached model evaluations.

:class:`DiagnosisState` holds the campaign, the split, the per-experiment data
(:class:`~crane_env.sysid.terms.ExperimentState`), the current base parameters
and the caches of replays, modes and matches; its methods evaluate the models
the steps of :mod:`crane_env.sysid.diagnosis` compare (replay, modes of the model
with new degrees of freedom, the normalised residuals :meth:`DiagnosisState.terms`).
The steps themselves (estimates, fits, selection) are functions of this state in
:mod:`~crane_env.sysid.estimation`, :mod:`~crane_env.sysid.fitting` and
:mod:`~crane_env.sysid.selection`.
"""

from __future__ import annotations

import contextlib
import json
import math
from collections.abc import Callable, Sequence

import numpy as np

from crane_env.model.extensions import build_model
from crane_env.model.parameters import CraneParameters
from crane_env.sysid.campaign import Campaign
from crane_env.sysid.replay import replay_experiment
from crane_env.sysid.terms import (
    FREQ_FLOOR,
    MATCH_GATE,
    OUTLIER,
    ExperimentState,
    ReplayResult,
    dof_effects,
    split_ids,
)
from crane_env.util.threads import blas_threads


class DiagnosisState:
    """Data, current parameters and caches of one diagnosis run.

    Parameters
    ----------
    campaign
        The campaign (at least two experiments).
    nominal
        The data sheet's parameters (``campaign.load_parameters()``).
    extensions
        Names of the extensions to try.
    min_snr
        Smallest amplitude / standard error of a used modal estimate.
    """

    def __init__(self, campaign: Campaign, nominal: CraneParameters, extensions: list[str],
                 min_snr: float) -> None:  # fmt: skip
        self.campaign = campaign
        self.nominal = nominal
        self.params = nominal
        self.min_snr = min_snr
        self.extensions = extensions
        cal, held = split_ids(campaign.ids)
        self.split = {"calibration": cal, "held_out": held}
        self.exps: dict[str, ExperimentState] = {}
        for e in campaign.experiments:
            self.exps[e.id] = ExperimentState(e, "calibration" if e.id in cal else "held_out")
        self.s_jib, self.s_tower = campaign.sensor_positions()
        self.notes: list[str] = []
        self.calibration = None
        #: experiment id -> direction -> modal estimates
        self.estimates: dict[str, dict[str, list]] = {}
        self.replay_cache: dict[tuple, ReplayResult | None] = {}
        self.modes_cache: dict[tuple, object] = {}
        #: identifies self.params in the caches (joint calibrations swap it)
        self.params_token = 0
        self.n_tokens = 1
        self.matched_cache: dict[tuple, dict] = {}
        self.scored_cache: dict[str, dict] = {}
        #: extension -> (params, token) of its joint calibration
        self.joint_fits: dict[str, tuple] = {}
        #: :func:`crane_env.sysid.estimation.calibration_extras`, once
        self.cal_extras: dict | None = None
        self.threads: int | None = 1
        self.ray_tasks: dict | None = None  # {"max_retries": n}: fan out as Ray tasks
        #: processes of :meth:`map` (forked copies of this diagnosis; 1: serial)
        self.workers = 1
        #: no progress bar (one is drawn on standard error only when it is a terminal)
        self.quiet = False

    # ------------------------------------------------------------- fan-out
    def map(self, fn: Callable, items: Sequence, what: str) -> list:
        """``[fn(self, item) for item in items]``: serially, in ``workers`` forked
        processes, or as Ray tasks when ``ray_tasks`` is set.

        Serially and in worker processes, a progress bar per step on standard error
        (``what``; only on a terminal, never with ``quiet``).

        The tasks get a copy of this diagnosis (forked, or put in Ray's object store
        once per call) and return plain results that are merged here in input order,
        so the outcome is the serial one. ``fn`` must be a module-level function.
        """
        items = list(items)
        if self.ray_tasks is not None and len(items) >= 2:
            from crane_env.util.raytools import ray_map

            return ray_map(fn, items, shared=self, what=what, **self.ray_tasks)
        from crane_env.util.forkmap import fork_imap
        from crane_env.util.progress import progress

        with progress(total=len(items), desc=f"identify: {what}", quiet=self.quiet) as bar:
            out = []
            for r in fork_imap(fn, items, self, self.workers, child_setup=_serial_copy):
                out.append(r)
                bar.update()
        return out

    @property
    def fans_out(self) -> bool:
        """Whether :meth:`map` runs its tasks in copies of this diagnosis."""
        return self.ray_tasks is not None or self.workers > 1

    def __getstate__(self) -> dict:
        d = dict(self.__dict__)
        d["ray_tasks"] = None  # a shipped copy computes serially
        d["workers"] = 1
        d["quiet"] = True  # ... and draws no progress bar
        return d

    def new_token(self) -> int:
        """A cache token for a new set of base parameters (:meth:`using`)."""
        token = self.n_tokens
        self.n_tokens += 1
        return token

    @contextlib.contextmanager
    def using(self, params: CraneParameters, token: int):
        """Evaluate with other base parameters (``token`` names them in the caches)."""
        saved = self.params, self.params_token
        self.params, self.params_token = params, token
        try:
            yield
        finally:
            self.params, self.params_token = saved

    # ---------------------------------------------------------------- replay
    def replay_key(self, eid: str, effects: dict) -> tuple:
        """Cache key of the replay of ``eid`` with ``effects`` at the current parameters."""
        return (eid, json.dumps(effects, sort_keys=True), self.params_token)

    def prefetch_replays(self, keys: Sequence[tuple[str, dict]]) -> None:
        """Replay ``(experiment id, effects)`` pairs missing from the cache (fanned out)."""
        todo, seen = [], set()
        for eid, effects in keys:
            k = self.replay_key(eid, effects)
            if k not in self.replay_cache and k not in seen and self.exps[eid].replayable:
                seen.add(k)
                todo.append((eid, effects))
        for (eid, effects), rep in zip(todo, self.map(replay_task, todo, "replay"),
                                       strict=True):  # fmt: skip
            self.replay_cache[self.replay_key(eid, effects)] = rep

    def replay(self, eid: str, effects: dict) -> ReplayResult | None:
        """Time-domain replay of one experiment with ``effects`` (cached)."""
        key = self.replay_key(eid, effects)
        if key not in self.replay_cache:
            self.replay_cache[key] = self.replay_uncached(eid, effects)
        return self.replay_cache[key]

    def replay_uncached(self, eid: str, effects: dict) -> ReplayResult | None:
        """:func:`crane_env.sysid.replay.replay_experiment` at the current parameters."""
        return replay_experiment(self.exps[eid], effects, self.params, self.s_jib, self.s_tower)

    # ----------------------------------------------------------------- costs
    def terms(self, ids: Sequence[str], effects: dict, replay: bool = True,
              modal: bool = True, drive_only: bool = False) -> dict[str, np.ndarray]:  # fmt: skip
        """Normalised residuals of ``ids``: frequency, damping and replay z terms."""
        rf, rz, rr = [], [], []
        dof = dof_effects(effects)
        for eid in ids:
            ed = self.exps[eid]
            if modal:
                for t in ed.terms:
                    if t.scored:
                        a, b = t.residuals(effects)
                        rf.append(a)
                        rz.append(b)
                if dof:  # the frequencies of the model with new DOFs, on their universe
                    keys = self.universe(eid, [effects])
                    rf[len(rf) - sum(t.scored for t in ed.terms):] = [
                        self.freq_residual(eid, k, effects) for k in keys]  # fmt: skip
            if replay and ed.replayable and (ed.has_cmd or not drive_only):
                rep = self.replay(eid, effects)
                if rep is not None:
                    rr.extend(rep.z.values() if rep.z else [1e3])
        return {"frequency": np.array(rf), "damping": np.array(rz), "replay": np.array(rr)}

    # ------------------------------------------------- frequency extensions
    def modes_with(self, eid: str, effects: dict):
        """Modes (eq. 55) of the model with the DOF ``effects`` at the record's window position."""
        from crane_env.modal.analysis import modal_analysis
        from crane_env.sysid.estimators import window_position

        dof = dof_effects(effects)
        key = (eid, json.dumps(dof, sort_keys=True), self.params_token)
        if key not in self.modes_cache:
            e = self.exps[eid].exp
            x_tr, l = window_position(e)
            model = build_model(self.params, e.modal_operating_point(), dof)
            self.modes_cache[key] = modal_analysis(model, x_tr, l, check=False)
        return self.modes_cache[key]

    def base_scored(self, eid: str) -> dict[tuple[str, int], float]:
        """``(direction, estimate index) -> f_extra`` of the base model's scored terms."""
        if eid in self.scored_cache:
            return self.scored_cache[eid]
        out = self.scored_cache[eid] = {}
        for t in self.exps[eid].terms:
            if t.scored:
                est = self.estimates[eid][t.direction]
                i = next(j for j, m in enumerate(est) if m.frequency == t.f_meas)
                out[(t.direction, i)] = t.f_extra
        return out

    def matched(self, eid: str, effects: dict, gate: float = MATCH_GATE
                ) -> dict[tuple[str, int], float]:  # fmt: skip
        """``(direction, estimate index) -> model frequency [Hz]`` within ``gate``."""
        from crane_env.sysid.estimators import match_modes

        key = (eid, json.dumps(dof_effects(effects), sort_keys=True), self.params_token, gate)
        if key in self.matched_cache:
            return self.matched_cache[key]
        res = self.modes_with(eid, effects)
        out = self.matched_cache[key] = {}
        for d, est in self.estimates[eid].items():
            for mt in match_modes(est, res, d, rel_tol=gate):
                i = next(j for j, m in enumerate(est) if m is mt.estimate)
                out[(d, i)] = mt.model_frequency
        return out

    def universe(self, eid: str, effects_list: Sequence[dict]) -> list[tuple[str, int]]:
        """Estimates scored when comparing the models of ``effects_list``.

        The base model's scored terms plus every estimate that a model with new
        degrees of freedom in ``effects_list`` matches within ``MATCH_GATE``.
        """
        keys = set(self.base_scored(eid))
        for eff in effects_list:
            if dof_effects(eff):
                keys |= set(self.matched(eid, eff))
        return sorted(keys)

    def freq_residual(self, eid: str, key: tuple[str, int], effects: dict,
                      nearest: bool = False) -> float:  # fmt: skip
        """Normalised frequency residual of one estimate for the model with ``effects``.

        ``OUTLIER`` if the model has no mode of that direction within ``MATCH_GATE``
        (``nearest``: the nearest mode of the direction, no gate, for the fit).
        """
        d, i = key
        s = self.estimates[eid][d][i]
        if nearest:
            res = self.modes_with(eid, effects)
            fm = res.frequency_hz[[j for j in range(res.n_modes) if res.directions[j] == d]]
            f_m = float(fm[np.argmin(np.abs(np.log(fm / s.frequency)))])
        else:
            f_m = self.matched(eid, effects).get(key)
            if f_m is None:
                return OUTLIER
        f_extra = self.base_scored(eid).get(key, 0.0)
        sf = math.sqrt(s.frequency_std**2 + (FREQ_FLOOR * f_m) ** 2 + f_extra**2)
        return (s.frequency - f_m) / sf

    def freq_terms(self, ids: Sequence[str], effects_list: Sequence[dict]
                   ) -> list[np.ndarray]:  # fmt: skip
        """Frequency residuals of each model of ``effects_list`` on their common universe."""
        keys = [(eid, k) for eid in ids for k in self.universe(eid, effects_list)]
        return [np.array([self.freq_residual(eid, k, eff) for eid, k in keys])
                for eff in effects_list]  # fmt: skip


def _serial_copy(dg: DiagnosisState) -> None:
    """In a worker process: its copy maps serially and draws no progress bar."""
    dg.workers = 1
    dg.quiet = True


# ======================================================= fan-out task
def replay_task(dg: DiagnosisState, job: tuple[str, dict]) -> ReplayResult | None:
    """One Ray task of :meth:`DiagnosisState.prefetch_replays`: replay ``(id, effects)``."""
    eid, effects = job
    with blas_threads(dg.threads):
        return dg.replay_uncached(eid, effects)


__all__ = ["DiagnosisState", "replay_task"]

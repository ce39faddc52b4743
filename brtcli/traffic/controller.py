"""The per-step decision logic for an outside simulator (a SUMO co-simulation, a test bench).

``PairwiseController.step(t, vehicles)`` takes the vehicles present now, each as
``(vid, approach, kind, s, v)`` (approach 1 or 2; kind "CAV" or "CHV"; s the rear bumper's
travelled distance in m, 0 at the control-zone entry, the conflict zone at the store's
[s_enter, s_exit]; v in m/s), and returns the signal of each approach and the acceleration of
every CAV for the coming step. It keeps the passing order and the pair decisions between calls,
with exactly the join, platoon, cut and head-pair logic of the built-in simulation
(``engine.Intersection``) and the same input rules (``kernel.control_inputs``).

Vehicles of one approach must appear in lane order (a new one behind those already seen) and
must not overtake; a vehicle that is no longer listed has left. Event times (join, zone entry
and exit) are the step times at which the controller first sees them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from brtcli.traffic import kernel as K
from brtcli.traffic.engine import Intersection
from brtcli.traffic.spec import TrafficSpec

KINDS = {"CAV": K.CAV, "CHV": K.CHV}
SIGNAL_WORDS = {1: "green", 0: "red", 2: "yellow"}


@dataclass
class StepResult:
    signals: dict[int, str]  # approach (1, 2) -> "green", "red" or (timed signals) "yellow"
    cav_accel: dict  # vid -> m/s^2 over the coming step
    order: list  # passing order (vids) of the vehicles past the join point, not yet cleared


class PairwiseController:
    """Signals and CAV inputs from the stored tubes, step by step, for vehicles simulated
    elsewhere. ``policy``: paper, min-delay, fcfs, fixed-time or actuated; ``capacity``: most vehicles
    over the controller's life."""

    def __init__(self, tables, spec: TrafficSpec, policy: str = "paper", capacity: int = 100_000):
        self.x = Intersection(tables, spec, policy, capacity)
        self.ids: dict = {}  # vid -> internal id
        self.vids: list = []
        self._acc = np.zeros(capacity)
        self._sig = np.ones(2, dtype=np.int64)

    def step(self, t: float, vehicles) -> StepResult:
        x = self.x
        F, IV = x.F, x.IV
        x.tvec[0] = float(t)
        seen = set()
        z = x.sc.zone
        for vid, approach, kind, s, v in vehicles:
            if vid not in self.ids:
                a = int(approach) - 1
                if a not in (0, 1) or kind not in KINDS:
                    raise ValueError(f"vehicle {vid!r}: approach must be 1 or 2 and kind CAV or CHV")
                i = x.inject(a, KINDS[kind], float(s), float(v))
                IV[i, K.I_JOINED] = 0  # joins below, at its event
                IV[i, K.I_TRIG] = 0
                self.ids[vid] = i
                self.vids.append(vid)
            i = self.ids[vid]
            seen.add(i)
            F[i, K.F_S], F[i, K.F_V] = float(s), float(v)
            if IV[i, K.I_JOINED] == 0 and s >= x.s_join:
                IV[i, K.I_JOINED], F[i, K.F_TJOIN] = 1, t
            if IV[i, K.I_TRIG] == 0 and s >= 0:
                IV[i, K.I_TRIG], F[i, K.F_TTRIG] = 2, t
            if IV[i, K.I_IN] == 0 and s >= z.s1_enter + K.EPS_S:
                IV[i, K.I_IN], F[i, K.F_TIN] = 1, t
            if IV[i, K.I_OUT] == 0 and s >= z.s1_exit:
                IV[i, K.I_OUT], F[i, K.F_TOUT] = 1, t
        for i in range(x.n):
            if IV[i, K.I_STATUS] == K.ACTIVE and i not in seen:
                IV[i, K.I_STATUS], F[i, K.F_TDONE] = K.DONE, t
                if IV[i, K.I_OUT] == 0:
                    IV[i, K.I_OUT] = 1  # it has left: nobody waits for it any more
        for a in (0, 1):
            while (x.C[K.C_HEAD0 + a] < x.C[K.C_NEXT0 + a]
                   and IV[x.lanes[a, x.C[K.C_HEAD0 + a]], K.I_STATUS] == K.DONE):
                x.C[K.C_HEAD0 + a] += 1
        x._set_order([i for i in x.order_list() if IV[i, K.I_OUT] == 0])
        pending = [i for i in range(x.n) if IV[i, K.I_JOINED] == 1]
        for i in sorted(pending, key=x._join_key):
            x.on_join(i)
        if not x.timed:
            for _ in range(4):
                if not K.head_pair_due(F[: x.n], IV[: x.n], x.order, x.C[K.C_NORDER], x.s_hi):
                    break
                x.on_head_pair()
            x._resolve_cuts()  # a clearance may have left a CHV that may go facing red
        tab = x.tables
        K.control_inputs(F[: x.n], IV[: x.n], x.lanes, x.lane_n, x.C, x.order, x.tvec, tab.value,
                         tab.p_v1, tab.p_v2, tab.lo, tab.h, x.s_hi, x.P, self._acc, self._sig)
        cav = {self.vids[i]: float(self._acc[i]) for i in seen if IV[i, K.I_KIND] == K.CAV
               and IV[i, K.I_STATUS] == K.ACTIVE}
        return StepResult(signals={a + 1: SIGNAL_WORDS[int(self._sig[a])] for a in (0, 1)},
                          cav_accel=cav, order=[self.vids[i] for i in x.order_list()])

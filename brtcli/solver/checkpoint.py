"""Checkpoints of a running computation, so that a crash or Ctrl-C loses little work.

A checkpoint is one .npz file (values, time windows and snapshots of both goals, the step count
and tau, the scenario's hash and name) in ``<store>.checkpoint/``, replaced atomically (written to
a temporary file ``.state.PID.npz``, then renamed) so a kill -9 during a save leaves the previous
one intact. ``load`` checks everything against the scenario before a computation continues from
it: a damaged or foreign checkpoint is a CheckpointError, never silently ignored.
"""

from __future__ import annotations

import os
import shutil
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from brtcli.errors import CheckpointError
from brtcli.solver.march import GOALS, MarchState


def checkpoint_dir(store_path: str | Path) -> Path:
    p = Path(store_path)
    return p.with_name(p.name + ".checkpoint")


@dataclass(frozen=True)
class CheckpointInfo:
    """What a checkpoint file says about itself (read without loading the arrays)."""

    scenario_hash: str
    scenario_name: str | None
    step: int
    tau: float


# Saving a checkpoint may take at most this share of the wall time: after a save that took w
# seconds the next one waits at least w / MAX_SAVE_SHARE (a 101^4 state is 1.6 GB, several
# seconds a save, so the 60 s default would otherwise cost about a tenth of the run).
MAX_SAVE_SHARE = 0.05


class Checkpointer:
    """Saves a MarchState at most every ``every_s`` seconds of wall time (0: every step), and
    never so often that saving takes more than MAX_SAVE_SHARE of the wall time (except with
    ``every_s`` = 0, which saves every step: what the kill-loop tests need)."""

    def __init__(self, store_path: str | Path, scenario_hash: str, every_s: float,
                 scenario_name: str = ""):
        self.dir = checkpoint_dir(store_path)
        self.file = self.dir / "state.npz"
        self.hash = scenario_hash
        self.name = scenario_name
        self.every_s = every_s
        self._last = time.monotonic()
        self.saves = 0
        self.last_save_s = 0.0  # wall time the latest save took

    def interval(self) -> float:
        """Seconds to wait after the latest save: ``every_s``, longer if saves are slow."""
        if self.every_s == 0:
            return 0.0
        return max(self.every_s, self.last_save_s / MAX_SAVE_SHARE)

    def maybe_save(self, st: MarchState) -> None:
        if time.monotonic() - self._last >= self.interval():
            self.save(st)

    def save(self, st: MarchState) -> None:
        arrays = {"tau": np.float64(st.tau), "step": np.int64(st.step),
                  "scenario_hash": np.array(self.hash), "scenario_name": np.array(self.name)}
        for g in GOALS:
            arrays[f"value_{g}"] = st.value[g]
            arrays[f"tw_{g}"] = st.tw[g]
            for h, snap in st.snapshots.get(g, {}).items():
                arrays[f"snap_{g}_{h!r}"] = snap
        tmp = self.dir / f".state.{os.getpid()}.npz"
        started = time.monotonic()
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            with open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, self.file)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise CheckpointError(f"{self.file}: could not save the checkpoint: {exc}") from None
        self._last = time.monotonic()
        self.last_save_s = self._last - started
        self.saves += 1

    def exists(self) -> bool:
        return self.file.is_file()

    def info(self) -> CheckpointInfo:
        """The checkpoint's scenario and step; CheckpointError when the file is unreadable."""
        try:
            with np.load(self.file) as z:
                name = str(z["scenario_name"]) if "scenario_name" in z.files else None
                return CheckpointInfo(str(z["scenario_hash"]), name or None, int(z["step"]),
                                      float(z["tau"]))
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise CheckpointError(f"{self.file}: the checkpoint is damaged ({_short(exc)})") from None

    def load(self, grid_shape: tuple[int, ...], steps: list[float],
             snapshots: tuple[float, ...]) -> MarchState:
        """The saved state, checked against the scenario's grid, step schedule and snapshot
        horizons; CheckpointError if it is damaged or belongs to another scenario."""
        info = self.info()
        if info.scenario_hash != self.hash:
            who = f"scenario '{info.scenario_name}'" if info.scenario_name else "another scenario"
            raise CheckpointError(f"{self.dir}: the checkpoint belongs to {who} (hash "
                                  f"{info.scenario_hash}), not to '{self.name}' ({self.hash})")
        bad = CheckpointError(f"{self.file}: the checkpoint is damaged or inconsistent with the "
                              "scenario")
        if not 0 <= info.step <= len(steps):
            raise bad
        if abs(info.tau - (steps[info.step - 1] if info.step else 0.0)) > 1e-9:
            raise bad
        try:
            with np.load(self.file) as z:
                value = {g: z[f"value_{g}"].copy() for g in GOALS}
                tw = {g: z[f"tw_{g}"].copy() for g in GOALS}
                snaps: dict[int, dict[float, np.ndarray]] = {g: {} for g in GOALS}
                for key in z.files:
                    if key.startswith("snap_"):
                        _, g, h = key.split("_", 2)
                        snaps[int(g)][float(h)] = z[key].copy()
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as exc:
            raise CheckpointError(f"{self.file}: the checkpoint is damaged ({_short(exc)})") from None
        for a in (*value.values(), *tw.values(), *(s for d in snaps.values() for s in d.values())):
            if a.shape != tuple(grid_shape) or a.dtype != np.float32:
                raise bad
        reached = {h for h in snapshots if h <= info.tau + 1e-9}
        if any(set(snaps[g]) != reached for g in GOALS):
            raise bad
        return MarchState(tau=info.tau, step=info.step, value=value, tw=tw, snapshots=snaps)

    def stale_files(self) -> list[Path]:
        """Temporary files of interrupted saves (``.state.PID.npz``)."""
        if not self.dir.is_dir():
            return []
        return sorted(p for p in self.dir.iterdir()
                      if p.name.startswith(".state.") and p.name.endswith(".npz"))

    def remove(self) -> None:
        shutil.rmtree(self.dir, ignore_errors=True)


def _short(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__

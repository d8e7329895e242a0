"""A run folder's ``runlog.npz``: every array of a :class:`~sitl.runlog.RunLog` (plant extras and events included)
and the scenario facts the figures and the recording need (:class:`RunContext`), so ``sitl plot`` can draw a run
again later without its scenario file.  Written whole through a temporary file (:func:`sitl.outputs.write_atomic`).
"""

from __future__ import annotations

import time
import zipfile
import zlib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import IO, Any

import numpy as np

from sitl.entities import BULK_MIN_UAVS
from sitl.outputs import write_atomic
from sitl.runlog import RunLog
from sitl.scenario import Scenario
from sitl.schema import params_from_spec

#: File names a run writes next to summary.json.
RECORDING_NAME = "recording.rrd"
RUNLOG_NAME = "runlog.npz"
#: Key prefixes of the npz round trip: plant extras, and the three columns of the events.
_EXTRA_KEY = "extra__"
_EVENT_KEYS = ("events_t_s", "events_level", "events_text")
#: RunLog scalars kept in the npz.
_SCALARS = ("wall_time_s", "ticks_done", "states_missing")
#: The arrays a bulk npz (more than BULK_MIN_UAVS UAVs, see :func:`save_run_npz`) keeps exact.
EXACT = frozenset({"time_s", "position_m"})
#: zlib level of a bulk npz: the fastest (most of what it saves is runs of zeros).
BULK_DEFLATE_LEVEL = 1
#: A bulk npz stores an array as it is when a deflated probe of its first PROBE_BYTES keeps over this fraction.
STORE_ABOVE_RATIO = 0.8
PROBE_BYTES = 1 << 18


@dataclass(frozen=True, eq=False)
class RunContext:
    """The scenario facts the recorder and the figures need (saved with the log, so ``sitl plot`` needs no TOML).

    ``n_ticks``: the planned run length (0 if unknown).
    Obstacles: ``obstacle_centre_m`` (M, 2), ``obstacle_radius_m`` / ``obstacle_safe_radius_m`` (M,).
    """

    scenario: str
    method: str
    plant: str
    uav_ids: tuple[int, ...]
    d_s_m: float
    v_min_m_s: float
    v_max_m_s: float
    a_max_m_s2: float
    omega_max_rad_s: float
    da_max_m_s2: float
    dw_max_rad_s: float
    observer_tol: float
    transient_s: float
    n_ticks: int = 0
    obstacle_centre_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    obstacle_radius_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    obstacle_safe_radius_m: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @staticmethod
    def from_scenario(s: Scenario, method: str | None = None, plant: str | None = None) -> RunContext:
        obst = s.obstacles()
        return params_from_spec(
            RunContext,
            s.safety,
            s.bounds,
            s.disturbance_bounds,
            scenario=s.name,
            method=method or s.method,
            plant=plant or s.plant,
            uav_ids=tuple(u.id for u in s.uav),
            observer_tol=s.observer.converged_tol,
            transient_s=s.transient_s,
            n_ticks=s.n_ticks,
            obstacle_centre_m=obst.centre_m.copy(),
            obstacle_radius_m=np.array([o.radius_m for o in s.obstacle], dtype=float).reshape(-1),
            obstacle_safe_radius_m=obst.safe_radius_m.copy(),
        )


_CTX_PREFIX = "ctx__"


def save_run_npz(path: Path, ctx: RunContext, log: RunLog) -> Path:
    """Write the log (arrays, extras, events) and the context to ``path`` atomically (temp file + rename).

    A swarm of more than :data:`BULK_MIN_UAVS` UAVs keeps its time and positions exact but every other float array
    in float32 (7 significant digits, plenty for figures), deflated: a 1000-UAV minute is then tens of MB, not
    hundreds.  :func:`load_run_npz` gives float64 back either way."""
    arrays: dict[str, np.ndarray] = dict(log.arrays())
    arrays |= {name: np.asarray(getattr(log, name)) for name in _SCALARS}
    arrays |= {_EXTRA_KEY + name: v for name, v in log.extras.items()}
    ev = log.events
    arrays |= dict(zip(_EVENT_KEYS, (np.array([e[0] for e in ev], dtype=float), np.array([e[1] for e in ev], dtype=str),
                                    np.array([e[2] for e in ev], dtype=str)), strict=True))
    bulk = len(ctx.uav_ids) > BULK_MIN_UAVS
    if bulk:
        arrays = {k: v.astype(np.float32) if v.dtype == np.float64 and v.ndim > 1 and k not in EXACT else v
                  for k, v in arrays.items()}
    for f in fields(RunContext):
        arrays[_CTX_PREFIX + f.name] = np.asarray(getattr(ctx, f.name))
    return write_atomic(path, lambda fh: _write_npz(fh, arrays, BULK_DEFLATE_LEVEL if bulk else 0))


def _write_npz(fh: IO[bytes], arrays: dict[str, np.ndarray], level: int) -> None:
    """An .npz (a zip of .npy files, as ``np.load`` reads it), deflated at ``level`` (0: stored).  An array whose
    first bytes deflate to more than :data:`STORE_ABOVE_RATIO` of their size (float noise: positions, courses,
    commands) is stored as it is: deflating it would cost most of the write and save little."""
    method = zipfile.ZIP_DEFLATED if level else zipfile.ZIP_STORED
    with zipfile.ZipFile(fh, "w", method, compresslevel=level or None) as z:
        for name, value in arrays.items():
            value = np.asanyarray(value)
            entry: str | zipfile.ZipInfo = f"{name}.npy"
            if level and _incompressible(value, level):
                entry = zipfile.ZipInfo(f"{name}.npy", date_time=time.localtime()[:6])  # as zipfile dates its own
                entry.compress_type = zipfile.ZIP_STORED
            with z.open(entry, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, value, allow_pickle=False)


def _incompressible(value: np.ndarray, level: int) -> bool:
    """True when a deflated probe of the array's first :data:`PROBE_BYTES` keeps over STORE_ABOVE_RATIO of them."""
    if value.dtype.hasobject or value.nbytes < PROBE_BYTES:
        return False
    probe = np.ascontiguousarray(value).reshape(-1).view(np.uint8)[:PROBE_BYTES].tobytes()
    return len(zlib.compress(probe, level)) > STORE_ABOVE_RATIO * len(probe)


def load_run_npz(path: Path) -> tuple[RunContext, RunLog]:
    """Read what :func:`save_run_npz` wrote."""
    with np.load(path, allow_pickle=False) as data:
        items = {k: data[k] for k in data.files}
    ctx_kw: dict[str, Any] = {}
    for f in fields(RunContext):
        v = items.pop(_CTX_PREFIX + f.name)
        if f.name == "uav_ids":
            ctx_kw[f.name] = tuple(int(i) for i in v)
        elif v.ndim == 0:
            ctx_kw[f.name] = v.item()
        else:
            ctx_kw[f.name] = v
    names = {f.name for f in fields(RunLog)}
    items = {k: v.astype(np.float64) if v.dtype == np.float32 else v for k, v in items.items()}
    known = {k: (v.item() if v.ndim == 0 else v) for k, v in items.items() if k in names}
    known["extras"] = {k[len(_EXTRA_KEY):]: v for k, v in items.items() if k.startswith(_EXTRA_KEY)}
    if all(k in items for k in _EVENT_KEYS):
        known["events"] = [(float(t), str(lv), str(x)) for t, lv, x in zip(*(items[k] for k in _EVENT_KEYS),
                                                                           strict=True)]
    return RunContext(**ctx_kw), RunLog(**known)

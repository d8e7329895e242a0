"""Bench: how well the fw110 + inner-loop autopilot follows (a, omega), and how fast it runs.

Run from the repository root:

    .venv/bin/python bench/autopilot_tracking.py                # tracking, real-time factors, dt
    .venv/bin/python bench/autopilot_tracking.py --random-full  # + 10 random 60 s sequences
    .venv/bin/python bench/autopilot_tracking.py --trim-tables  # regenerate the trim tables
    .venv/bin/python bench/autopilot_tracking.py --autopilot fcs  # the same with the loops in JSBSim's FCS
    .venv/bin/python bench/autopilot_tracking.py --compare      # Python and FCS autopilots side by side

Tracking errors are the paper's disturbance as the plant measures it over each control step (50 Hz):
da = v' - a_cmd [m/s^2] (v = ground speed) and dw = course' - omega_cmd [rad/s]. They are reported over
all samples and over "settled" samples (at least 1 s after a command step). da_max / dw_max are the p99
over all samples of the step and sinusoid runs of one air condition (calm, or light turbulence =
MIL-F-8785C, severity 2, 15 kt at 20 ft); the maximum is printed beside them.

``--compare`` flies every check with both inner loops (``[jsbsim] autopilot = "python"`` and ``"fcs"``, see
``aircraft/fcs_autopilot.py``), prints them side by side with the targets of issue 4's acceptance points and the
disturbance bounds the JSBSim scenarios assume, and times the plants: JSBSim alone and the plant with each loop,
flown side by side in one process, each control step taken by each in turn and timed on its own (wall and
process CPU time), so that a busy machine slows all of them alike. ``--timing`` prints only the timing.
"""

from __future__ import annotations

import argparse
import math
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aircraft.jsbsim_config import AUTOPILOT_KINDS, JsbsimPlantConfig
from aircraft.jsbsim_plant import JsbsimPlant

ROOT = Path(__file__).resolve().parent.parent

CONTROL_DT_S = 0.02
"""Controller / lockstep period [s] (50 Hz)."""
CRUISE_SPEED_M_S = 20.0
CRUISE_ALT_M = 100.0
SETTLE_S = 1.0
"""Samples this long after a command step count as 'settled'."""
V_MIN, V_MAX, A_MAX, OMEGA_MAX = 14.0, 28.0, 1.0, 0.35
"""Scenario bounds of the fw110 (DESIGN section 4)."""
SPEED_GUARD_M_S = 1.0
"""Random commands never push the speed further out once within this of v_min / v_max."""
LIGHT_TURBULENCE = {"turbulence": "milspec", "turbulence_severity": 2}
TRIM_PROP_IXX_SLUG_FT2 = 0.1
"""Propeller inertia of the trim-only copy of the model (the real one does not trim, data sheet 4)."""

# targets of issue 4's acceptance points (docs/aircraft.md)
CRUISE_ALT_TOL_M, CRUISE_SPEED_TOL_M_S, CRUISE_DRIFT_TOL_DEG = 2.0, 0.5, 2.0
TURN_SETTLE_MAX_S, TURN_ALT_TOL_M, TURN_SIDESLIP_MAX_DEG = 2.0, 5.0, 3.0
ACCEL_MEAN_ERROR_MAX_M_S2 = 0.2
RANDOM_ALT_LOSS_MAX_M = 10.0
DISTURBANCE_BOUNDS = {"calm": (0.18, 0.276), "light": (0.79, 0.292)}
"""(da_max [m/s^2], dw_max [rad/s]) of the JSBSim scenarios' [disturbance_bounds] (jsbsim_5uav.toml calm,
jsbsim_5uav_turbulence.toml light): an inner loop must keep its p99 within them (at the printed precision,
2 and 3 decimals, which is how the bounds were taken from this bench)."""
TIMING_SIM_S = 60.0
"""Simulated length of one timed round of --compare / --timing [s]."""
TIMING_TURN_S = 1.0
"""The plants of a timed round take turns every this much simulated time [s]: long enough that each runs
from a warm cache (stepping three fleets step by step in turn doubled every cost), short enough that a change
of the machine's load hits all of them alike."""

Command = Callable[[float], tuple[float, float]]


@dataclass
class Run:
    """Samples of one flight at the control rate; arrays of shape (steps,)."""

    t: np.ndarray
    da: np.ndarray
    dw: np.ndarray
    settled: np.ndarray
    alt_dev: np.ndarray
    beta: np.ndarray
    speed: np.ndarray
    north: np.ndarray
    east: np.ndarray
    course: np.ndarray
    events: list
    wall_s: float


def fly(
    command: Command,
    duration_s: float,
    speed_m_s: float = CRUISE_SPEED_M_S,
    step_times: tuple[float, ...] = (),
    **config: object,
) -> Run:
    """Fly one aircraft under ``command(t) -> (a, omega)`` for ``duration_s`` seconds."""
    cfg = JsbsimPlantConfig(
        north_m=(0.0,),
        east_m=(0.0,),
        course_rad=(0.0,),
        speed_m_s=(speed_m_s,),
        altitude_m=CRUISE_ALT_M,
        **config,
    )
    n = round(duration_s / CONTROL_DT_S)
    rec = np.empty((n, 9))
    with JsbsimPlant(cfg) as plant:
        t0 = time.perf_counter()
        for k in range(n):
            a, om = command(k * CONTROL_DT_S)
            plant.step(np.array([a]), np.array([om]), CONTROL_DT_S)
            tel = plant.telemetry()
            s = plant.state()
            rec[k] = (
                plant.time_s,
                tel.disturbance_a_m_s2[0],
                tel.disturbance_omega_rad_s[0],
                tel.extras["altitude_m"][0] - CRUISE_ALT_M,
                tel.extras["sideslip_rad"][0],
                s.speed_m_s[0],
                s.north_m[0],
                s.east_m[0],
                s.course_rad[0],
            )
        wall = time.perf_counter() - t0
        events = plant.events()
    t = rec[:, 0]
    since = np.full(n, np.inf)
    for ts in (0.0, *step_times):
        after = t > ts
        since[after] = np.minimum(since[after], t[after] - ts)
    return Run(
        t,
        rec[:, 1],
        rec[:, 2],
        since >= SETTLE_S,
        rec[:, 3],
        rec[:, 4],
        rec[:, 5],
        rec[:, 6],
        rec[:, 7],
        rec[:, 8],
        events,
        wall,
    )


def step_command() -> tuple[Command, tuple[float, ...], float]:
    """omega steps 0 / +0.3 / -0.3 / 0 and a steps +1 / 0 / -0.8 / 0 (rad/s, m/s^2), 40 s."""
    om_steps = ((0.0, 0.0), (2.0, 0.3), (8.0, -0.3), (14.0, 0.0))
    a_steps = ((0.0, 0.0), (20.0, 1.0), (25.0, 0.0), (29.0, -0.8), (35.0, 0.0))

    def cmd(t: float) -> tuple[float, float]:
        om = [v for ts, v in om_steps if t >= ts][-1]
        a = [v for ts, v in a_steps if t >= ts][-1]
        return a, om

    times = tuple(ts for ts, _ in om_steps[1:]) + tuple(ts for ts, _ in a_steps[1:])
    return cmd, times, 40.0


def sine_command(t: float) -> tuple[float, float]:
    """a = 0.8 sin(2 pi t / 15) m/s^2, omega = 0.25 sin(2 pi t / 11) rad/s."""
    return 0.8 * math.sin(2.0 * math.pi * t / 15.0), 0.25 * math.sin(2.0 * math.pi * t / 11.0)


def pct(x: np.ndarray) -> str:
    x = np.abs(x[np.isfinite(x)])
    return f"p50 {np.percentile(x, 50):6.3f}  p99 {np.percentile(x, 99):6.3f}  max {x.max():6.3f}"


def tracking(label: str, **config: object) -> tuple[float, float, float, float]:
    """Step and sinusoid runs in one air condition; prints errors; returns da p99, da max, dw p99, dw max."""
    step_cmd, step_times, step_len = step_command()
    runs = {
        "steps": fly(step_cmd, step_len, step_times=step_times, **config),
        "sinusoid": fly(sine_command, 60.0, **config),
    }
    print(f"\n== {label} ==")
    for name, r in runs.items():
        print(f"  {name:9s} da = v' - a_cmd [m/s^2]    all: {pct(r.da)}   settled: {pct(r.da[r.settled])}")
        print(f"  {'':9s} dw = course' - omega [rad/s] all: {pct(r.dw)}   settled: {pct(r.dw[r.settled])}")
        print(
            f"  {'':9s} altitude deviation max {np.abs(r.alt_dev).max():.2f} m, sideslip max "
            f"{math.degrees(np.abs(r.beta).max()):.2f} deg "
            f"(p99 {math.degrees(np.percentile(np.abs(r.beta), 99)):.2f}),"
            f" speed {r.speed.min():.1f}..{r.speed.max():.1f} m/s, events {len(r.events)}"
        )
    da = np.abs(np.concatenate([r.da for r in runs.values()]))
    dw = np.abs(np.concatenate([r.dw for r in runs.values()]))
    res = (float(np.percentile(da, 99)), float(da.max()), float(np.percentile(dw, 99)), float(dw.max()))
    print(
        f"  => da_max = {res[0]:.2f} m/s^2 (max {res[1]:.2f}), dw_max = {res[2]:.3f} rad/s (max {res[3]:.3f})"
    )
    return res


TURN_CASES = ((20.0, 0.3), (20.0, -0.3), (14.0, 0.3), (28.0, 0.35))
"""(initial speed [m/s], omega [rad/s]) flown for acceptance point 2; its targets are set at TURN_TARGET_SPEED_M_S
(the other two cases are printed for the envelope's ends)."""
TURN_TARGET_SPEED_M_S = 20.0


@dataclass(frozen=True)
class Target:
    """One acceptance figure: its value, the bound it must stay within and whether it does."""

    label: str
    value: float
    limit: float
    unit: str

    @property
    def met(self) -> bool:
        return bool(self.value <= self.limit)


def acceptance(**config: object) -> list[Target]:
    """Figures of acceptance points 1-3 of issue 4 (calm air); prints them and returns them with their targets."""
    print("== acceptance 1-3 (calm air) ==")
    out: list[Target] = []
    r = fly(lambda t: (0.0, 0.0), 60.0, **config)
    alt, spd, drift = (float(np.abs(r.alt_dev).max()), float(np.abs(r.speed - CRUISE_SPEED_M_S).max()),
                       math.degrees(float(np.abs(r.course).max())))
    print(
        f"  1 cruise 60 s at 20 m/s, 100 m: altitude within {alt:.3f} m, speed within {spd:.3f} m/s, "
        f"course drift {drift:.3f} deg"
    )
    out += [Target("1 cruise altitude", alt, CRUISE_ALT_TOL_M, "m"),
            Target("1 cruise speed", spd, CRUISE_SPEED_TOL_M_S, "m/s"),
            Target("1 cruise course drift", drift, CRUISE_DRIFT_TOL_DEG, "deg")]
    for v0, om in TURN_CASES:
        r = fly(lambda t, om=om: (0.0, om), 12.0, speed_m_s=v0, **config)
        bad = np.flatnonzero(np.abs(r.dw) > 0.1 * abs(om))
        settle = (
            r.t[bad[-1] + 1] if bad.size and bad[-1] + 1 < r.t.size else (r.t[0] if not bad.size else np.inf)
        )
        alt, beta = float(np.abs(r.alt_dev).max()), math.degrees(float(np.abs(r.beta).max()))
        print(
            f"  2 omega {om:+.2f} rad/s at {v0:.0f} m/s: course rate within 10 % after {settle:.2f} s, "
            f"altitude within {alt:.2f} m, sideslip max {beta:.2f} deg"
        )
        if v0 != TURN_TARGET_SPEED_M_S:
            continue
        case = f"2 omega {om:+.2f} at {v0:.0f} m/s"
        out += [Target(f"{case}: settle", float(settle), TURN_SETTLE_MAX_S, "s"),
                Target(f"{case}: altitude", alt, TURN_ALT_TOL_M, "m"),
                Target(f"{case}: sideslip", beta, TURN_SIDESLIP_MAX_DEG, "deg")]

    def accel_cmd(t: float) -> tuple[float, float]:
        return (1.0 if t < 10.0 else -0.8), 0.0

    r = fly(accel_cmd, 22.5, speed_m_s=16.0, step_times=(10.0,), **config)
    up = (r.t > 1.0) & (r.t <= 10.0)
    down = r.t > 11.0
    print(
        f"  3 a = +1 (16 -> {r.speed[r.t <= 10.0][-1]:.1f} m/s) then -0.8 (-> {r.speed[-1]:.1f} m/s): "
        f"mean error after the first second {np.mean(r.da[up]):+.3f} / {np.mean(r.da[down]):+.3f} m/s^2 "
        f"(mean |error| {np.mean(np.abs(r.da[up])):.3f} / {np.mean(np.abs(r.da[down])):.3f})"
    )
    out += [Target("3 a = +1: |mean error|", abs(float(np.mean(r.da[up]))), ACCEL_MEAN_ERROR_MAX_M_S2, "m/s^2"),
            Target("3 a = -0.8: |mean error|", abs(float(np.mean(r.da[down]))), ACCEL_MEAN_ERROR_MAX_M_S2, "m/s^2")]
    return out


def real_time_factor(n_uav: int, duration_s: float = 60.0, autopilot: str = "python") -> float:
    """Simulated / wall time of n_uav aircraft with autopilots, stepped at the control rate (no telemetry)."""
    n = round(duration_s / CONTROL_DT_S)
    with JsbsimPlant(_fleet_config(n_uav, autopilot)) as plant:
        t0 = time.perf_counter()
        for k in range(n):
            a, om = sine_command(k * CONTROL_DT_S)
            plant.step(np.full(n_uav, a), np.full(n_uav, om), CONTROL_DT_S)
            plant.state()
        return duration_s / (time.perf_counter() - t0)


def dt_choice(**config: object) -> None:
    """The same 60 s sinusoid manoeuvre at the default physics step and at 1 kHz."""
    default_dt = JsbsimPlantConfig.__dataclass_fields__["physics_dt_s"].default
    ref = fly(sine_command, 60.0, physics_dt_s=0.001, **config)
    print("\n== physics step (60 s sinusoid manoeuvre vs the same at 1 ms) ==")
    for dt in sorted({0.002, default_dt, 0.005}):
        r = fly(sine_command, 60.0, physics_dt_s=dt, **config)
        d = np.hypot(r.north - ref.north, r.east - ref.east)
        mark = "  <- default" if dt == default_dt else ""
        print(f"  dt {dt * 1e3:.1f} ms: max position difference {d.max():.3f} m, final {d[-1]:.3f} m{mark}")


def random_command(seed: int, duration_s: float) -> Command:
    """Piecewise-constant random (a, omega) within the bounds, held 1-5 s; speed kept in [v_min, v_max]."""
    rng = np.random.default_rng(seed)
    times, values = [0.0], []
    while times[-1] < duration_s:
        values.append((rng.uniform(-A_MAX, A_MAX), rng.uniform(-OMEGA_MAX, OMEGA_MAX)))
        times.append(times[-1] + rng.uniform(1.0, 5.0))
    state = {"v": CRUISE_SPEED_M_S}

    def cmd(t: float) -> tuple[float, float]:
        i = int(np.searchsorted(times, t, side="right")) - 1
        a, om = values[i]
        v = state["v"]
        if (v < V_MIN + SPEED_GUARD_M_S and a < 0.0) or (v > V_MAX - SPEED_GUARD_M_S and a > 0.0):
            a = 0.0
        state["v"] = v + a * CONTROL_DT_S
        return a, om

    return cmd


def random_sequences(duration_s: float, count: int = 10, **config: object) -> tuple[float, int, bool]:
    """Acceptance point 4 at full length: no stall, no altitude loss > 10 m, no NaN. Returns the worst altitude
    loss [m], the number of events and whether any state was NaN."""
    print(f"\n== {count} random command sequences of {duration_s:.0f} s (light turbulence) ==")
    worst, n_events, any_nan = 0.0, 0, False
    for seed in range(count):
        r = fly(random_command(seed, duration_s), duration_s, seed=seed, **LIGHT_TURBULENCE, **config)
        nan = bool(np.isnan(r.speed).any())
        print(
            f"  seed {seed}: min altitude deviation {r.alt_dev.min():6.2f} m, speed {r.speed.min():.1f}.."
            f"{r.speed.max():.1f} m/s, NaN {nan}, "
            f"events {[e.kind for e in r.events]}"
        )
        worst = max(worst, -float(np.nanmin(r.alt_dev)))
        n_events += len(r.events)
        any_nan = any_nan or nan
    return worst, n_events, any_nan


def trim_tables() -> None:
    """Re-derive the autopilot's trim tables: JSBSim trim on a model copy with a larger prop inertia."""
    import jsbsim

    from aircraft.autopilot import FW110_GAINS

    g = 9.80665
    with tempfile.TemporaryDirectory() as tmp:
        dst = Path(tmp) / "aircraft" / "fw110"
        shutil.copytree(ROOT / "aircraft" / "fw110", dst)
        prop = dst / "Engines" / "fw110_prop.xml"
        text = prop.read_text()
        start = text.index("<ixx")
        end = text.index("</ixx>") + len("</ixx>")
        prop.write_text(text[:start] + f'<ixx unit="SLUG*FT2"> {TRIM_PROP_IXX_SLUG_FT2} </ixx>' + text[end:])
        jsbsim.FGJSBBase().debug_lvl = 0
        fdm = jsbsim.FGFDMExec(tmp)
        fdm.load_model("fw110")
        fdm.set_dt(0.001)

        def trim(v: float, accel: float) -> dict[str, float] | None:
            fdm["ic/h-sl-ft"] = CRUISE_ALT_M / 0.3048
            fdm["ic/vt-fps"] = v / 0.3048
            fdm["ic/gamma-deg"] = math.degrees(math.asin(accel / g))
            fdm["ic/psi-true-deg"] = 0.0
            fdm.run_ic()
            try:
                fdm.do_trim(1)
            except jsbsim.TrimFailureError:
                return None
            return {
                "throttle": fdm["fcs/throttle-cmd-norm"],
                "alpha": fdm["aero/alpha-rad"],
                "elevator": fdm["fcs/pitch-trim-cmd-norm"],
                "aileron": fdm["fcs/aileron-cmd-norm"],
                "rudder": fdm["fcs/rudder-cmd-norm"],
            }

        speeds = FW110_GAINS.trim_speed_m_s
        level = [trim(v, 0.0) for v in speeds]
        for key in ("alpha", "elevator", "aileron", "rudder"):
            print(key, tuple(round(row[key], 4) if row else None for row in level))
        print("ff_accel_m_s2", FW110_GAINS.ff_accel_m_s2)
        for v in speeds:
            row = [trim(v, a) for a in FW110_GAINS.ff_accel_m_s2]
            print(v, tuple(round(r["throttle"], 4) if r else None for r in row), "(None: trim saturated)")


def _within(value: float, bound: float, decimals: int) -> bool:
    """value <= bound at the precision the bound was printed with."""
    return round(value, decimals) <= bound


def compare(repeats: int, random_count: int) -> None:
    """Both inner loops side by side: acceptance targets, tracking figures, random sequences, real-time factors;
    ends with whether the FCS loop matches (every target met, p99 within the scenarios' bounds) and is faster."""
    kinds = AUTOPILOT_KINDS
    targets: dict[str, list[Target]] = {}
    track: dict[str, dict[str, tuple[float, float, float, float]]] = {}
    rand: dict[str, tuple[float, int, bool]] = {}
    for kind in kinds:
        print(f"\n######## autopilot = {kind!r} ########")
        targets[kind] = acceptance(autopilot=kind)
        track[kind] = {
            "calm": tracking(f"calm air ({kind})", autopilot=kind),
            "light": tracking(f"light turbulence ({kind})", seed=1, autopilot=kind, **LIGHT_TURBULENCE),
        }
        rand[kind] = random_sequences(60.0, random_count, autopilot=kind)

    print("\n######## side by side ########")
    print(f"  {'acceptance figure':42s} {'target':>10s} {'python':>9s} {'fcs':>9s}")
    rows = zip(*(targets[k] for k in kinds), strict=True)
    for row in rows:
        vals = "".join(f" {t.value:8.3f}{'' if t.met else '!'}" for t in row)
        print(f"  {row[0].label:42s} {'<= ' + format(row[0].limit, 'g') + ' ' + row[0].unit:>10s}{vals}")
    print(f"  {'tracking (p99 over step + sinusoid; max)':42s} {'bound':>10s} {'python':>16s} {'fcs':>16s}")
    ok_bounds = {k: True for k in kinds}
    for air, (da_b, dw_b) in DISTURBANCE_BOUNDS.items():
        for name, idx, bound, dec in (("da_max [m/s^2]", 0, da_b, 2), ("dw_max [rad/s]", 2, dw_b, 3)):
            cells = []
            for k in kinds:
                p99, mx = track[k][air][idx], track[k][air][idx + 1]
                inside = _within(p99, bound, dec)
                ok_bounds[k] = ok_bounds[k] and inside
                cells.append(f"{p99:7.3f} ({mx:5.3f}){'' if inside else '!'}")
            print(f"  {air + ' ' + name:42s} {'<= ' + format(bound, 'g'):>10s} " + " ".join(f"{c:>16s}" for c in cells))
    for k in kinds:
        worst, n_ev, nan = rand[k]
        print(f"  random sequences ({k}): worst altitude loss {worst:.2f} m (<= {RANDOM_ALT_LOSS_MAX_M:g}), "
              f"{n_ev} events, NaN {nan}")

    ok = {k: all(t.met for t in targets[k]) and ok_bounds[k] and rand[k][1] == 0 and not rand[k][2]
          and rand[k][0] <= RANDOM_ALT_LOSS_MAX_M for k in kinds}
    ratio = timing(repeats)
    print(f"\n  acceptance targets and disturbance bounds met: {ok}")
    print("  fcs / python CPU real-time factor (median): "
          + ", ".join(f"{n} aircraft {r:.3f}" for n, r in ratio.items())
          + " (the rounds above show how far one run is from another)")


def _fleet_config(n_uav: int, autopilot: str) -> JsbsimPlantConfig:
    return JsbsimPlantConfig(
        north_m=tuple(100.0 * i for i in range(n_uav)),
        east_m=(0.0,) * n_uav,
        course_rad=(0.0,) * n_uav,
        speed_m_s=(CRUISE_SPEED_M_S,) * n_uav,
        autopilot=autopilot,
    )


JSBSIM_ONLY = "jsbsim only"
"""Timed row: JSBSim's run() alone (no autopilot, surfaces held, no state read), the limit of the plant."""
FCS_CHANNEL_ONLY = "jsbsim + fcs channel"
"""Timed row: JSBSim's run() with the FCS autopilot's channel running (commands held, no plant step): less
``jsbsim only``, the channel's own cost; the ``fcs`` plant less this row, the plant's per-step bookkeeping."""


def interleaved(n_uav: int, duration_s: float) -> dict[str, tuple[float, float]]:
    """(wall, process-CPU) real-time factors of JSBSim alone, of JSBSim with the FCS channel, and of the plant
    with each inner loop, flown side by side in one process: the plants take turns of TIMING_TURN_S (the order
    alternating), each turn timed on its own, so a change of the machine's load hits all of them alike."""
    kinds = (JSBSIM_ONLY, FCS_CHANNEL_ONLY, *AUTOPILOT_KINDS)
    model = {JSBSIM_ONLY: "python", FCS_CHANNEL_ONLY: "fcs"}
    plants = {kind: JsbsimPlant(_fleet_config(n_uav, model.get(kind, kind))) for kind in kinds}
    wall = dict.fromkeys(kinds, 0.0)
    cpu = dict.fromkeys(kinds, 0.0)
    try:
        frames = round(TIMING_TURN_S / plants["python"].physics_dt_s)
        per_turn = round(TIMING_TURN_S / CONTROL_DT_S)
        for turn in range(round(duration_s / TIMING_TURN_S)):
            for kind in (kinds if turn % 2 == 0 else kinds[::-1]):
                plant = plants[kind]
                t0, c0 = time.perf_counter(), time.process_time()
                if kind in model:
                    plant.run_physics_only(frames)
                else:
                    for k in range(turn * per_turn, (turn + 1) * per_turn):
                        a, om = sine_command(k * CONTROL_DT_S)
                        plant.step(np.full(n_uav, a), np.full(n_uav, om), CONTROL_DT_S)
                        plant.state()
                wall[kind] += time.perf_counter() - t0
                cpu[kind] += time.process_time() - c0
    finally:
        for plant in plants.values():
            plant.close()
    return {kind: (duration_s / wall[kind], duration_s / cpu[kind]) for kind in kinds}


def timing(repeats: int) -> dict[int, float]:
    """:func:`interleaved` for 1 and 5 aircraft, ``repeats`` rounds; prints every round's real-time factors and
    the FCS / Python ratio of process-CPU real-time factors, and returns {n: median ratio}."""
    print(f"\n== real-time factor: {repeats} rounds of {TIMING_SIM_S:.0f} s, the plants in {TIMING_TURN_S:g} s turns "
          "(wall / process CPU; sinusoid command, control 50 Hz, autopilot 100 Hz, physics 2.5 ms) ==")
    frames_per_s = 1.0 / JsbsimPlantConfig.__dataclass_fields__["physics_dt_s"].default
    out = {}
    for n in (1, 5):
        ratios = []
        for r in range(repeats):
            f = interleaved(n, TIMING_SIM_S)
            ratios.append(f["fcs"][1] / f["python"][1])
            cells = "  ".join(f"{kind}: {w:4.0f}x / {c:4.0f}x ({1e6 / (c * frames_per_s * n):4.1f} us)"
                              for kind, (w, c) in f.items())
            print(f"  {n} aircraft, round {r}: {cells}  fcs / python (CPU) {ratios[-1]:.3f}")
        out[n] = float(np.median(ratios))
        print(f"  {n} aircraft: fcs / python CPU real-time factor, median {out[n]:.3f} "
              f"(range {min(ratios):.3f}..{max(ratios):.3f}); in brackets: CPU per aircraft and physics step")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--trim-tables", action="store_true", help="regenerate the trim tables and exit")
    parser.add_argument("--random-full", action="store_true", help="also run 10 random 60 s sequences")
    parser.add_argument("--autopilot", choices=AUTOPILOT_KINDS, default="python",
                        help="which inner loop flies (default python)")
    parser.add_argument("--compare", action="store_true", help="both inner loops side by side")
    parser.add_argument("--timing", action="store_true", help="only the real-time factors of --compare")
    parser.add_argument("--repeats", type=int, default=3,
                        help="timed rounds per fleet size in --compare / --timing (default 3)")
    parser.add_argument("--random-count", type=int, default=10, help="random sequences per loop in --compare")
    args = parser.parse_args()
    if args.trim_tables:
        trim_tables()
        return
    if args.compare:
        compare(args.repeats, args.random_count)
        return
    if args.timing:
        timing(args.repeats)
        return

    ap = args.autopilot
    acceptance(autopilot=ap)
    calm = tracking("calm air", autopilot=ap)
    light = tracking("light turbulence (MIL-F-8785C, severity 2, W20 15 kt)", seed=1, autopilot=ap,
                     **LIGHT_TURBULENCE)
    print("\n== disturbance bounds for the HOCBF (p99 over all samples; max in brackets) ==")
    print(f"  calm:  da_max {calm[0]:.2f} m/s^2 ({calm[1]:.2f}), dw_max {calm[2]:.3f} rad/s ({calm[3]:.3f})")
    print(
        f"  light: da_max {light[0]:.2f} m/s^2 ({light[1]:.2f}), dw_max {light[2]:.3f} rad/s ({light[3]:.3f})"
    )

    print("\n== real-time factor (60 s, autopilot 100 Hz, control 50 Hz) ==")
    for n in (1, 5):
        print(f"  {n} aircraft: {real_time_factor(n, autopilot=ap):.0f}x real time")
    dt_choice(autopilot=ap)
    if args.random_full:
        random_sequences(60.0, autopilot=ap)


if __name__ == "__main__":
    main()

"""Bench: identify how the fw110 + autopilot answers (a, omega) commands, for one scenario's air conditions.

Run from the repository root:

    .venv/bin/python bench/identify_inner_loop.py scenarios/jsbsim_5uav.toml
    .venv/bin/python bench/identify_inner_loop.py scenarios/jsbsim_5uav_turbulence.toml --flights 5
    .venv/bin/python bench/identify_inner_loop.py scenarios/jsbsim_5uav.toml --roll-rate-ff 1.0 --lags-only
    .venv/bin/python bench/identify_inner_loop.py scenarios/jsbsim_5uav_dispersed.toml --flights 5 \
        --set 'dispersion.wind_speed_m_s=[8.0, 8.0]' --set 'dispersion.turbulence_severity=[4, 4]'

It flies single aircraft (the scenario's ``[jsbsim]`` conditions: wind, turbulence, physics step) at the
scenario's control period and prints:

1. the reachable acceleration vs speed: a far-too-strong deceleration command (idle throttle) and a
   far-too-strong acceleration command swept through the speed bounds; ``a_min(v)`` is ``--margin`` times the
   idle deceleration (the ``[input_model]`` table of method ``dob_hocbf``);
2. the lags of a and omega steps (dead time, first-order time constant), optionally with the autopilot's
   roll-rate feedforward (``AutopilotGains.roll_rate_ff``);
3. the residual d = (v' - a_cmd, course' - omega_cmd) under random commands shaped as the method shapes them
   (held 0.5-4 s, inside the reachable box, through the scenario's command rate limits): its rate per tick and
   what the scenario's disturbance observer leaves of it (the error e = d - d_hat) against the bound derived from
   the rate, ebar = R dt / lam.  The ``[disturbance_observer]`` keys R are the largest rates seen, rounded up.

The figures are printed; nothing is timed.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from aircraft.identification import binned_mean, per_tick_change, step_lag  # noqa: E402
from aircraft.jsbsim_plant import JsbsimPlant  # noqa: E402
from controller.disturbance_observer import DobParams, DobState, InputModel, observe, remember  # noqa: E402
from sitl.builders import input_model_params  # noqa: E402
from sitl.fleet import jsbsim_config, uav_seed  # noqa: E402
from sitl.scenario import Scenario, load_scenario  # noqa: E402

#: Commands far beyond what the aircraft reaches (idle / full throttle) [m/s^2].
SATURATING_A_M_S2 = 5.0
#: Speed margin of the sweeps beyond the scenario's bounds [m/s].
SWEEP_MARGIN_M_S = 1.5
#: Samples this long after the start of a sweep are the throttle's transient and are skipped [s].
SWEEP_SETTLE_S = 1.5
#: Step sizes of the lag test [m/s^2, rad/s], the cruise speed it starts from [m/s], its timing [s].
STEP_A_M_S2, STEP_W_RAD_S, STEP_SPEED_M_S, STEP_AT_S, STEP_LEN_S = 0.5, 0.2, 20.0, 2.0, 8.0
#: Random commands: hold times [s], flight length [s], a guard on the speed bounds [m/s].
HOLD_MIN_S, HOLD_MAX_S, RANDOM_LEN_S, SPEED_GUARD_M_S = 0.5, 4.0, 120.0, 1.5
#: Samples skipped at the start of a random flight (the observer's start-up, covered by its own bound) [s].
RANDOM_SKIP_S = 1.0
#: Bound keys are rounded up to this step.
ROUND_STEP = 0.05
#: When the largest rate gives an error bound R dt at or above the input authority (the scenario loader refuses
#: it), the keys proposed instead are this percentile of the rate [%]; the rows then do not cover the rest.
FALLBACK_PERCENTILE = 99.0


def fly(s: Scenario, speed_m_s: float, duration_s: float, command, seed_offset: int = 0,
        roll_rate_ff: float = 0.0) -> dict[str, np.ndarray]:
    """One aircraft under ``command(k, v, course, u_prev) -> (a, omega)``; per tick: t, v, course, commands,
    residuals."""
    cfg = jsbsim_config(s, 1)
    gains = replace(cfg.gains, roll_rate_ff=roll_rate_ff) if roll_rate_ff else cfg.gains
    cfg = replace(cfg, north_m=(0.0,), east_m=(0.0,), course_rad=(0.0,), speed_m_s=(speed_m_s,),
                  seed=uav_seed(s, 1) + seed_offset, gains=gains)
    dt = s.control_dt_s
    n = round(duration_s / dt)
    rec = {name: np.zeros(n) for name in ("t", "v", "course", "a", "w", "da", "dw")}
    with JsbsimPlant(cfg) as plant:
        st = plant.state()
        u_prev = (0.0, 0.0)
        for k in range(n):
            v, course = float(st.speed_m_s[0]), float(st.course_rad[0])
            a, w = command(k, v, course, u_prev)
            plant.step(np.array([a]), np.array([w]), dt)
            d_a, d_w = plant.disturbance()
            rec["t"][k], rec["v"][k], rec["course"][k] = k * dt, v, course
            rec["a"][k], rec["w"][k], rec["da"][k], rec["dw"][k] = a, w, d_a[0], d_w[0]
            u_prev = (a, w)
            st = plant.state()
    return rec


def flown_rates(rec: dict[str, np.ndarray], air: InputModel | None) -> tuple[np.ndarray, np.ndarray]:
    """Per tick the speed and the acceleration the input model's box is on: the ground speed and its rate, or,
    with an air-relative model, the airspeed and its rate (the flown ground rates taken through the air)."""
    achieved = np.stack([rec["a"] + rec["da"], rec["w"] + rec["dw"]], axis=1)
    if air is None or not air.air_relative:
        return rec["v"], achieved[:, 0]
    coupling = air.coupling(rec["v"], rec["course"])
    return coupling.airspeed_m_s, coupling.to_air(achieved)[:, 0]


def reachable(s: Scenario, air: InputModel | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speeds (1 m/s steps over the bounds) and the idle deceleration and full-throttle acceleration there
    (through the air, at the airspeed, with an air-relative ``air`` model)."""
    b = s.bounds
    speeds = np.arange(math.floor(b.v_min_m_s), math.ceil(b.v_max_m_s) + 1.0)
    span = b.v_max_m_s - b.v_min_m_s + 2 * SWEEP_MARGIN_M_S
    lo, hi = b.v_min_m_s - SWEEP_MARGIN_M_S, b.v_max_m_s + SWEEP_MARGIN_M_S
    out = []
    for sign, v0 in ((-1.0, hi), (1.0, lo)):
        def cmd(k: int, v: float, course: float, u: tuple[float, float], sign: float = sign) -> tuple[float, float]:
            inside = lo <= v <= hi  # saturate only inside the swept range, then hold the speed
            return (sign * SATURATING_A_M_S2 if inside else 0.0), 0.0

        rec = fly(s, v0, SWEEP_SETTLE_S + span / 0.5, cmd)
        use = (rec["t"] >= SWEEP_SETTLE_S) & (rec["a"] != 0.0)
        speed, accel = flown_rates(rec, air)
        out.append(binned_mean(speed[use], accel[use], speeds, 0.5))
    return speeds, out[0], out[1]


def lags(s: Scenario, roll_rate_ff: float) -> None:
    """Dead time and time constant of a and omega steps at cruise."""
    for name, step in (("a", (STEP_A_M_S2, 0.0)), ("omega", (0.0, STEP_W_RAD_S))):
        def cmd(k: int, v: float, course: float, u: tuple[float, float], step=step) -> tuple[float, float]:
            return step if k * s.control_dt_s >= STEP_AT_S else (0.0, 0.0)

        rec = fly(s, STEP_SPEED_M_S, STEP_LEN_S, cmd, roll_rate_ff=roll_rate_ff)
        col = 0 if name == "a" else 1
        achieved = (rec["a"] + rec["da"]) if col == 0 else (rec["w"] + rec["dw"])
        lag = step_lag(rec["t"], achieved, STEP_AT_S, 0.0, step[col])
        print(f"  {name} step {step[col]:+.2f} at {STEP_SPEED_M_S:.0f} m/s: dead time {lag.dead_time_s:.2f} s, "
              f"first-order time constant {lag.time_constant_s:.2f} s")


def random_flights(s: Scenario, model: InputModel, count: int) -> list[dict[str, np.ndarray]]:
    """Random commands held 0.5-4 s inside the reachable box, through the model's rate limits."""
    dt, b = s.control_dt_s, s.bounds
    flights = []
    for f in range(count):
        rng = np.random.default_rng([s.seed, f])
        n = round(RANDOM_LEN_S / dt)
        target = np.zeros((n, 2))
        k = 0
        while k < n:
            hold = round(rng.uniform(HOLD_MIN_S, HOLD_MAX_S) / dt)
            target[k:k + hold] = (rng.uniform(0.0, 1.0), rng.uniform(-b.omega_max_rad_s, b.omega_max_rad_s))
            k += hold

        def cmd(k: int, v: float, course: float, u: tuple[float, float], target=target) -> tuple[float, float]:
            coupling = model.coupling(np.array([v]), np.array([course])) if model.air_relative else None
            speed = np.array([v]) if coupling is None else coupling.airspeed_m_s
            u_prev = np.array([u]) if coupling is None else coupling.to_air(np.array([u]))
            lo, hi = model.box(speed, u_prev, dt)
            a_frac, w = target[k]
            a = lo[0, 0] + a_frac * (model.a_max_m_s2 - lo[0, 0])  # anywhere in [a_min(v), a_max]
            if (v < b.v_min_m_s + SPEED_GUARD_M_S and a < 0) or (v > b.v_max_m_s - SPEED_GUARD_M_S and a > 0):
                a = 0.0
            u_box = np.clip([[a, w]], lo, hi)
            return tuple((u_box if coupling is None else coupling.to_ground(u_box))[0])

        flights.append(fly(s, s.leader.speed_m_s, RANDOM_LEN_S, cmd, seed_offset=f))
    return flights


def observer_errors(rec: dict[str, np.ndarray], dob: DobParams, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """e = d - d_hat per tick (T, 2) of the observer run on a flight's own telemetry, and its bound (T, 2)."""
    n = rec["t"].size
    st = DobState.start(1)
    err, bound = np.zeros((n, 2)), np.zeros((n, 2))
    for k in range(n):
        st = observe(st, dob, rec["v"][k:k + 1], rec["course"][k:k + 1], dt)
        err[k] = (rec["da"][k], rec["dw"][k]) - st.d_hat[0]
        bound[k] = dob.bound(st.n_measured, dt)[0]
        st = remember(st, rec["v"][k:k + 1], rec["course"][k:k + 1], np.array([[rec["a"][k], rec["w"][k]]]))
    return err, bound


def stats(x: np.ndarray) -> str:
    x = np.abs(x[np.isfinite(x)])
    return f"p99 {np.percentile(x, 99):.3f}  p99.9 {np.percentile(x, 99.9):.3f}  max {x.max():.3f}"


def round_up(x: float) -> float:
    return math.ceil(x / ROUND_STEP - 1e-9) * ROUND_STEP


def fallback(rate: float, rates: np.ndarray, authority: float, dt: float, name: str) -> float:
    """``rate`` if its error bound ``rate dt`` is below ``authority``; otherwise the FALLBACK_PERCENTILE rate
    (printed, with what it leaves uncovered), or ``rate`` again when even that does not fit."""
    if rate * dt < authority:
        return rate
    alt = round_up(float(np.percentile(np.abs(rates[np.isfinite(rates)]), FALLBACK_PERCENTILE)))
    print(f"  {name} {rate:.2f}: its bound {rate * dt:.3f} is not below the input authority {authority:.3f}, so no "
          f"observer bound covers every tick here")
    if alt * dt >= authority:
        print(f"  (the p{FALLBACK_PERCENTILE:g} rate {alt:.2f} does not fit either)")
        return rate
    print(f"  [disturbance_observer] {name} = {alt:.2f}   (p{FALLBACK_PERCENTILE:g} rate, rounded up: bound "
          f"{alt * dt:.3f}; the rows do not cover the rest, and a run's summary says how much of it)")
    return alt


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("scenario", help="scenario TOML file (its [jsbsim] conditions, bounds and observer)")
    parser.add_argument("--flights", type=int, default=3, help=f"random {RANDOM_LEN_S:.0f} s flights")
    parser.add_argument("--margin", type=float, default=0.9, help="a_min(v) = margin * idle deceleration")
    parser.add_argument("--roll-rate-ff", type=float, default=0.0, help="the autopilot's roll_rate_ff for the lags")
    parser.add_argument("--lags-only", action="store_true", help="only part 2")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE",
                        help="override a scenario field (TOML value), as `sitl run --set`: e.g. the worst case of a "
                             "[dispersion] range")
    args = parser.parse_args()
    s = load_scenario(args.scenario, args.sets)
    dt = s.control_dt_s
    j = s.jsbsim
    print(f"== {s.name}: {j.aircraft}, turbulence {j.turbulence} (severity {j.turbulence_severity}), wind "
          f"({j.wind_north_m_s}, {j.wind_east_m_s}) m/s N/E, control period {dt} s ==")

    if args.lags_only:
        print(f"\n2. lags (roll_rate_ff {args.roll_rate_ff})")
        lags(s, args.roll_rate_ff)
        return
    print("\n1. reachable acceleration vs speed (level flight)")
    air = input_model_params(s)
    speeds, idle, full = reachable(s, air)
    if air is not None and air.air_relative:
        print(f"  (air-relative input model: speeds are airspeeds, accelerations the airspeed's rate, in the wind "
              f"{list(air.wind_ned_m_s)} m/s N/E)")
    for v, lo, hi in zip(speeds, idle, full, strict=True):
        print(f"  {v:4.0f} m/s: idle {lo:+.3f} m/s^2, full throttle {hi:+.3f} m/s^2")
    # a bin the sweep did not reach takes its slower neighbour's (smaller) deceleration: conservative
    for k in np.flatnonzero(~np.isfinite(idle)):
        below = np.flatnonzero(np.isfinite(idle[:k]))
        idle[k] = idle[below[-1]] if below.size else idle[np.isfinite(idle)][0]
        print(f"  ({speeds[k]:.0f} m/s not reached by the sweep: {idle[k]:+.3f} from the nearest slower bin)")
    a_min = np.maximum(args.margin * idle, -s.bounds.a_max_m_s2)
    print(f"  [input_model] a_min_speed_m_s = {[float(v) for v in speeds]}")
    print(f"  [input_model] a_min_m_s2 = {[round(float(a), 3) for a in a_min]}   (margin {args.margin})")

    print(f"\n2. lags (roll_rate_ff {args.roll_rate_ff})")
    lags(s, args.roll_rate_ff)

    print("\n3. residual under shaped random commands")
    model = air if air is not None else InputModel(s.bounds.a_max_m_s2, s.bounds.omega_max_rad_s,
                                                   tuple(float(v) for v in speeds), tuple(float(a) for a in a_min))
    print(f"  command rate limits: a {model.a_rate_m_s3} m/s^3, omega {model.omega_rate_rad_s2} rad/s^2")
    flights = random_flights(s, model, args.flights)
    skip = round(RANDOM_SKIP_S / dt)
    da = np.concatenate([f["da"][skip:] for f in flights])
    dw = np.concatenate([f["dw"][skip:] for f in flights])
    rate_a = np.concatenate([per_tick_change(f["da"][skip:], dt) for f in flights])
    rate_w = np.concatenate([per_tick_change(f["dw"][skip:], dt) for f in flights])
    print(f"  residual d_a [m/s^2]:        {stats(da)}")
    print(f"  residual d_w [rad/s]:        {stats(dw)}")
    print(f"  its rate per tick [m/s^3]:   {stats(rate_a)}")
    print(f"  its rate per tick [rad/s^2]: {stats(rate_w)}")
    r_a, r_w = round_up(float(rate_a.max())), round_up(float(rate_w.max()))
    print(f"  [disturbance_observer] rate_a_m_s3 = {r_a:.2f}, rate_w_rad_s2 = {r_w:.2f}   (largest rate, rounded up)")
    authority = (min(model.a_max_m_s2, -model.a_min(np.array([0.5 * (s.bounds.v_min_m_s + s.bounds.v_max_m_s)]))[0]),
                 s.bounds.omega_max_rad_s)
    r_a, r_w = (fallback(r, x, limit, dt, name) for r, x, limit, name in
                ((r_a, rate_a, authority[0], "rate_a_m_s3"), (r_w, rate_w, authority[1], "rate_w_rad_s2")))
    o = s.disturbance_observer
    dob = DobParams(o.tau_a_s if o else 0.0, o.tau_w_s if o else 0.0, r_a, r_w, s.disturbance_bounds.da_max_m_s2,
                    s.disturbance_bounds.dw_max_rad_s)
    errs = [observer_errors(f, dob, dt) for f in flights]
    e = np.concatenate([x[0][skip:] for x in errs])
    ebar = dob.steady_bound(dt)
    for c, name, unit in ((0, "a", "m/s^2"), (1, "omega", "rad/s")):
        over = np.abs(e[:, c]) > ebar[c]
        print(f"  observer error e_{name} [{unit}]: {stats(e[:, c])}; bound {ebar[c]:.4f}, "
              f"{100 * over.mean():.3f} % of samples over it, max / bound {np.abs(e[:, c]).max() / ebar[c]:.2f}")


if __name__ == "__main__":
    main()

"""``sitl plant``: JSBSim UAVs behind their MAVLink endpoints, in one process (wiring only).

Per UAV and tick k: read its plant, publish tick k on its endpoint (LOCAL_POSITION_NED every tick; ATTITUDE,
VFR_HUD, GLOBAL_POSITION_INT every ``aux_every_ticks``; HEARTBEAT once a second of sim time), wait for tick k's
command and step the plant under its endpoint's (a, omega).  In lockstep each UAV does so on its own: it flies
tick k as soon as its command is in and publishes tick k + 1 at once, so one UAV's telemetry is on its way
while the next one flies (the UAVs are independent JSBSim instances: the order changes no number).  In wall
mode all UAVs publish tick k together, then the process serves commands until tick k + 1's wall time.

What was flown is written to an ``.npz`` part (:mod:`sitl.parts`; rewritten as it flies): true double-precision
states and the measured disturbance under their :class:`~sitl.runlog.RunLog` names, the plant extras
(:data:`EXTRAS`: altitude and the wind every tick; roll, airspeed and throttle on the ticks they are read, NaN
between; the applied commands and a per-tick ``failsafe`` flag), refused-command counts, the refused datagrams /
frames / commands by reason (``rejected_reasons`` (R,), ``rejected_counts`` (G, R)), and the link events
(``event_t_s``, ``event_uav``, ``event_kind``, ``event_text``).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from aircraft.jsbsim_plant import JsbsimPlant
from bridge.commands import FAILSAFE
from bridge.lockstep import WallPacer
from bridge.mapping import AuxSample, VehicleSample
from bridge.plant_endpoint import Home, PlantEndpoint, poll_all, wait_ready
from bridge.wire import Address
from sitl.builders import command_limits, measures_wind, tick_clock
from sitl.fleet import build_plants
from sitl.parts import EXTRA_PREFIX, PartWriter, ProgressWriter, event_arrays
from sitl.runlog import WIND_EXTRAS
from sitl.scenario import Scenario

log = logging.getLogger(__name__)

#: A HEARTBEAT goes out every this many seconds of sim time.
HEARTBEAT_PERIOD_S = 1.0
#: Plant extras read with the aux telemetry (every ``mavlink.aux_every_ticks``) and kept in the part.
AUX_EXTRAS = ("roll_rad", "airspeed_m_s", "throttle")
#: Every extra a plant part carries: state rows (T + 1, G) first, then tick rows (T, G).
EXTRAS = ("altitude_m", *AUX_EXTRAS, *WIND_EXTRAS, "a_applied", "omega_applied", "failsafe")


@dataclass(frozen=True)
class PlantProcessOptions:
    """UAV ids (1-based) this process flies, where its endpoints listen, extra peers, output files."""

    uav_ids: tuple[int, ...]
    gcs_peers: tuple[Address, ...] = ()
    part_path: Path | None = None
    progress_path: Path | None = None
    signing_key: bytes | None = None  #: the run's key (from the supervisor); None: the scenario's, if any
    report: Callable[[str], None] | None = None  #: where a started-by-hand process says what it does


def _samples(plant: JsbsimPlant, time_ms: int, home_alt_m: float,
             with_aux: bool = True) -> tuple[VehicleSample, AuxSample | None, float, float]:
    """Tick sample (with the wind the aircraft's air data measure), aux sample (None unless ``with_aux``: the
    extras are read only then), ground speed [m/s] and course [rad] of a single-UAV plant."""
    st = plant.state()
    v_n = float(st.speed_m_s[0] * np.cos(st.course_rad[0]))
    v_e = float(st.speed_m_s[0] * np.sin(st.course_rad[0]))
    down, v_down = plant.vertical()
    w = plant.wind_ned()
    sample = VehicleSample(time_ms, float(st.north_m[0]), float(st.east_m[0]), float(down[0]), v_n, v_e,
                           float(v_down[0]), (float(w[0, 0]), float(w[0, 1])))
    if not with_aux:
        return sample, None, float(st.speed_m_s[0]), float(st.course_rad[0])
    x = plant.telemetry().extras
    aux = AuxSample(
        roll_rad=float(x["roll_rad"][0]), pitch_rad=float(x["pitch_rad"][0]), yaw_rad=float(x["yaw_rad"][0]),
        roll_rate_rad_s=float(x["p_rad_s"][0]), pitch_rate_rad_s=float(x["q_rad_s"][0]),
        yaw_rate_rad_s=float(x["r_rad_s"][0]), airspeed_m_s=float(x["airspeed_m_s"][0]),
        climb_rate_m_s=float(x["climb_rate_m_s"][0]), throttle=float(x["throttle"][0]),
        lat_deg=float(x["lat_deg"][0]), lon_deg=float(x["lon_deg"][0]),
        alt_msl_m=float(x["altitude_m"][0]) + home_alt_m, alt_rel_m=float(x["altitude_m"][0]),
    )
    return sample, aux, float(st.speed_m_s[0]), float(st.course_rad[0])


def run_plant_process(s: Scenario, opts: PlantProcessOptions) -> int:
    """Fly UAVs ``opts.uav_ids`` for the scenario's duration; returns 0 when every tick was flown."""
    clock = tick_clock(s)
    m = s.mavlink
    ids = opts.uav_ids
    n_ticks, dt = s.n_ticks, s.control_dt_s
    g = len(ids)
    rec = {
        "time_s": np.zeros(n_ticks + 1), "position_m": np.zeros((n_ticks + 1, g, 2)),
        "speed_m_s": np.zeros((n_ticks + 1, g)), "course_rad": np.zeros((n_ticks + 1, g)),
        "disturbance_a": np.full((n_ticks, g), np.nan), "disturbance_omega": np.full((n_ticks, g), np.nan),
    }
    extras = {"altitude_m": np.zeros((n_ticks + 1, g)),
              **{name: np.full((n_ticks + 1, g), np.nan) for name in (*AUX_EXTRAS, *WIND_EXTRAS)},
              "a_applied": np.zeros((n_ticks, g)), "omega_applied": np.zeros((n_ticks, g)),
              "failsafe": np.zeros((n_ticks, g), dtype=bool)}
    done = 0
    recorded = -1  # the last tick whose state row was written
    loop_wall = 0.0
    plants: list[JsbsimPlant] = []
    endpoints: list[PlantEndpoint] = []
    progress = ProgressWriter(opts.progress_path, n_ticks)

    def part() -> dict[str, np.ndarray]:
        flown = max(0, min(done, recorded))  # state rows 0..flown are all written
        return {**rec, **{EXTRA_PREFIX + k: v for k, v in extras.items()}, **_counts(endpoints, g),
                "uav_ids": np.array(ids), "ticks_done": np.array(flown), "loop_wall_s": np.array(loop_wall)}

    writer = PartWriter(opts.part_path, part)
    try:
        plants = build_plants(s, ids)
        limits = command_limits(s)
        key = opts.signing_key if opts.signing_key is not None else m.signing_key()
        home = Home(s.jsbsim.home_lat_deg, s.jsbsim.home_lon_deg, s.jsbsim.home_alt_m)
        for i, p in zip(ids, plants, strict=True):
            endpoints.append(PlantEndpoint(i, (m.host, m.plant_base_port + i), limits, clock,
                                           float(p.state().speed_m_s[0]), opts.gcs_peers, signing_key=key,
                                           failsafe_after_s=m.failsafe_after_s, home=home,
                                           aux_every_ticks=m.aux_every_ticks, autopilot=p.autopilots[0],
                                           agent_wind=measures_wind(s)))
        if opts.report is not None:
            where = ", ".join(f"UAV {i} on udp {h}:{p}" for i, (h, p) in zip(
                ids, (ep.socket.address for ep in endpoints), strict=True))
            opts.report(f"plant: {where} ({m.clock} clock, {'signed' if key else 'unsigned'} links, "
                        f"{s.duration_s:g} s)")
        hb_every = max(1, round(HEARTBEAT_PERIOD_S / dt))
        home_alt = s.jsbsim.home_alt_m

        def open_tick(c: int, k: int) -> None:  # record UAV c's state at tick k and publish it
            with_aux = k % m.aux_every_ticks == 0 or endpoints[c].wants_aux(k)  # a ground station's rates
            sample, aux, speed, course = _samples(plants[c], clock.time_ms(k), home_alt, with_aux)
            rec["position_m"][k, c] = (sample.north_m, sample.east_m)
            rec["speed_m_s"][k, c] = speed
            rec["course_rad"][k, c] = course
            extras["altitude_m"][k, c] = -sample.down_m  # the altitude above home, exactly
            for name, value in zip(WIND_EXTRAS, sample.wind_ned_m_s, strict=True):
                extras[name][k, c] = value
            if aux is not None:
                extras["roll_rad"][k, c] = aux.roll_rad
                extras["airspeed_m_s"][k, c] = aux.airspeed_m_s
                extras["throttle"][k, c] = aux.throttle
            endpoints[c].publish(k, sample, speed, aux, k % hb_every == 0)

        def fly_tick(c: int, k: int) -> None:  # step UAV c over tick k under its endpoint's command
            ep, p = endpoints[c], plants[c]
            a, w = ep.command(dt)
            p.step(np.array([a]), np.array([w]), dt)
            d_a, d_om = p.disturbance()
            extras["a_applied"][k, c], extras["omega_applied"][k, c] = a, w
            extras["failsafe"][k, c] = ep.commands.in_failsafe
            rec["disturbance_a"][k, c] = d_a[0]
            rec["disturbance_omega"][k, c] = d_om[0]

        rec["time_s"][:] = [clock.time_s(k) for k in range(n_ticks + 1)]
        loop0 = time.perf_counter()
        if clock.lockstep:
            # each UAV flies its tick as soon as its own command is in, and publishes the next one at once
            ticks = [0] * g
            for c in range(g):
                open_tick(c, 0)
            recorded = 0
            flying = list(range(g)) if n_ticks > 0 else []
            while flying:
                ready = [flying[j] for j in wait_ready([endpoints[c] for c in flying], clock, m.failsafe_wait_s)]
                for c in ready:
                    fly_tick(c, ticks[c])
                    ticks[c] += 1
                    open_tick(c, ticks[c])
                flying = [c for c in flying if ticks[c] < n_ticks]
                done = recorded = min(ticks)
                progress.update(done)
                loop_wall = time.perf_counter() - loop0
                writer.update()
        else:
            pacer = WallPacer(dt / m.speedup)
            for k in range(n_ticks + 1):
                while (left := pacer.remaining(k)) > 0:
                    poll_all(endpoints, left)
                for c in range(g):
                    open_tick(c, k)
                recorded = k
                if k == n_ticks:
                    break
                poll_all(endpoints, 0.0)
                for c in range(g):
                    fly_tick(c, k)
                done = k + 1
                progress.update(done)
                loop_wall = time.perf_counter() - loop0
                writer.update()
        return 0
    finally:
        writer.write()
        if opts.report is not None:
            refused = sum(sum(ep.rejected_packets.values()) for ep in endpoints)
            failsafes = sum(1 for ep in endpoints for e in ep.commands.events if e[1] == FAILSAFE)
            opts.report(f"plant: UAV(s) {','.join(map(str, ids))} flew {max(0, min(done, recorded))} of {n_ticks} "
                        f"ticks; {refused} packets refused, {failsafes} failsafe(s)")
        for ep in endpoints:
            if ep.commands.rejected:
                log.warning("UAV %d refused commands: %s", ep.uav_id, dict(ep.commands.rejected))
            for t, _kind, text in ep.commands.events:
                log.info("UAV %d at %.2f s: %s", ep.uav_id, t, text)
            ep.close()
        for p in plants:
            p.close()
        progress.close()


def _counts(endpoints: Sequence[PlantEndpoint], g: int) -> dict[str, np.ndarray]:
    out = {name: np.zeros(g, dtype=int) for name in (
        "rejected_commands", "stale_setpoints", "future_setpoints", "bad_data", "acks_sent", "unsupported_commands")}
    for c, ep in enumerate(endpoints):
        out["rejected_commands"][c] = ep.commands.rejected_total
        out["stale_setpoints"][c] = ep.counters.stale_setpoints
        out["future_setpoints"][c] = ep.counters.future_setpoints
        out["acks_sent"][c] = ep.counters.acks_sent
        out["unsupported_commands"][c] = ep.counters.unsupported_commands
        out["bad_data"][c] = ep.guard.rejected.get("bad_crc", 0)
    rejected = [ep.rejected_packets for ep in endpoints]
    reasons = sorted({r for c in rejected for r in c})
    out["rejected_reasons"] = np.array(reasons, dtype=str)
    out["rejected_counts"] = np.array([[c.get(r, 0) for r in reasons] for c in rejected], dtype=int).reshape(
        len(endpoints), len(reasons))
    out.update(event_arrays([(t, ep.uav_id, kind, text) for ep in endpoints for t, kind, text in ep.commands.events]))
    return out

"""What a JSBSim plant is built from (:class:`JsbsimPlantConfig`) and the tables it is checked against, apart from the
plant so that a scenario can be loaded and checked without importing JSBSim (:mod:`aircraft.jsbsim_plant`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from aircraft.autopilot import FW110_GAINS, AutopilotGains

KNOT_M_S = 0.514444

TURBULENCE_TYPES = {"none": 0, "milspec": 3, "tustin": 4}
"""JSBSim ``atmosphere/turb-type`` codes (MIL-F-8785C Dryden, discretised two ways)."""

MILSPEC_W20_BY_SEVERITY_KT = {0: 0.0, 1: 15.0, 2: 15.0, 3: 15.0, 4: 30.0, 5: 30.0, 6: 45.0, 7: 45.0}
"""Wind at 20 ft [kt] used when the config gives none. Below 1000 ft JSBSim's MIL-F-8785C model takes its
intensity from this wind only (sigma_w = 0.1 W20); MIL-F-8785C calls 15 / 30 / 45 kt light / moderate /
severe. The severity index (probability of exceedance, 0 = off) matters above 1000 ft."""

AUTOPILOT_GAINS: dict[str, AutopilotGains] = {"fw110": FW110_GAINS}
"""Default autopilot gains per aircraft model name."""

AUTOPILOT_KINDS = ("python", "fcs")
"""Where the inner loop runs: ``python`` (:class:`aircraft.autopilot.Autopilot`, between JSBSim steps) or ``fcs``
(the same loops as a JSBSim ``<system>`` run by JSBSim's flight control system, :mod:`aircraft.fcs_autopilot`)."""


@dataclass(frozen=True)
class EnvelopeLimits:
    """Thresholds of the plant's events (SI, rad)."""

    stall_alpha_rad: float = math.radians(13.2)
    """Angle of attack of CLmax of the fw110 (stall)."""
    stall_airspeed_m_s: float = 10.0
    """Airspeed below which a 'stall' event is raised whatever alpha says."""
    min_airspeed_m_s: float = 12.0
    max_airspeed_m_s: float = 32.0
    max_bank_rad: float = math.radians(60.0)
    max_pitch_rad: float = math.radians(30.0)
    altitude_loss_m: float = 10.0
    """An 'altitude_loss' event when the aircraft is this far below its held altitude."""


@dataclass(frozen=True)
class JsbsimPlantConfig:
    """Everything a :class:`JsbsimPlant` needs; per-UAV tuples have one entry per UAV.

    ``speed_m_s`` is the initial ground speed and ``course_rad`` the initial course over ground; the
    aircraft starts level and trimmed at ``altitude_m`` above the home point (a scalar for all, or one
    per UAV). Wind is the steady wind in NED [m/s] (the direction it blows towards). ``turbulence`` is
    'none', 'milspec' or 'tustin'; ``turbulence_severity`` the MIL-F-8785C probability-of-exceedance
    index 1..7 (0 = off); ``turbulence_w20_m_s`` the wind at 20 ft that sets the intensity at low
    altitude (None = from the severity, see :data:`MILSPEC_W20_BY_SEVERITY_KT`). ``seed`` seeds every
    instance differently but reproducibly (:meth:`instance_seeds`).
    """

    north_m: tuple[float, ...]
    east_m: tuple[float, ...]
    course_rad: tuple[float, ...]
    speed_m_s: tuple[float, ...]
    altitude_m: float | tuple[float, ...] = 100.0
    aircraft: str = "fw110"
    physics_dt_s: float = 0.0025
    autopilot_rate_hz: float = 100.0
    wind_north_m_s: float = 0.0
    wind_east_m_s: float = 0.0
    wind_down_m_s: float = 0.0
    turbulence: str = "none"
    turbulence_severity: int = 2
    turbulence_w20_m_s: float | None = None
    seed: int = 0
    home_lat_deg: float = 47.397742
    home_lon_deg: float = 8.545594
    home_alt_m: float = 0.0
    """Ground elevation at home above sea level [m]; altitudes are above it."""
    gains: AutopilotGains | None = None
    """None = :data:`AUTOPILOT_GAINS` of ``aircraft``."""
    autopilot: str = "python"
    """One of :data:`AUTOPILOT_KINDS`: the Python inner loop or the same loops in JSBSim's FCS."""
    envelope: EnvelopeLimits = field(default_factory=EnvelopeLimits)

    def __post_init__(self) -> None:
        n = len(self.north_m)
        if n == 0:
            raise ValueError("JsbsimPlantConfig needs at least one UAV")
        for name in ("east_m", "course_rad", "speed_m_s"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"JsbsimPlantConfig.{name} needs {n} entries (one per UAV)")
        if not isinstance(self.altitude_m, (int, float)) and len(self.altitude_m) != n:
            raise ValueError(f"JsbsimPlantConfig.altitude_m needs one value or {n}")
        if self.turbulence not in TURBULENCE_TYPES:
            raise ValueError(f"turbulence must be one of {sorted(TURBULENCE_TYPES)}, not {self.turbulence!r}")
        if self.turbulence_severity not in MILSPEC_W20_BY_SEVERITY_KT:
            raise ValueError("turbulence_severity must be an integer 0..7")
        if self.autopilot not in AUTOPILOT_KINDS:
            raise ValueError(f"autopilot must be one of {list(AUTOPILOT_KINDS)}, not {self.autopilot!r}")
        if self.physics_dt_s <= 0.0 or self.autopilot_rate_hz <= 0.0:
            raise ValueError("physics_dt_s and autopilot_rate_hz must be positive")
        ratio = 1.0 / (self.autopilot_rate_hz * self.physics_dt_s)
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise ValueError("the autopilot period must be a whole number of physics steps")

    @property
    def n_uav(self) -> int:
        return len(self.north_m)

    def altitudes_m(self) -> tuple[float, ...]:
        """Initial (and held) altitude of every UAV above home [m]."""
        if isinstance(self.altitude_m, (int, float)):
            return (float(self.altitude_m),) * self.n_uav
        return tuple(float(h) for h in self.altitude_m)

    def instance_seeds(self) -> tuple[int, ...]:
        """One reproducible random seed per UAV, all different, derived from ``seed``."""
        state = np.random.SeedSequence(self.seed).generate_state(self.n_uav, dtype=np.uint32)
        return tuple(int(s) % (2**31 - 1) for s in state)

    def w20_m_s(self) -> float:
        """Wind at 20 ft that sets the turbulence intensity [m/s]."""
        if self.turbulence_w20_m_s is not None:
            return float(self.turbulence_w20_m_s)
        return MILSPEC_W20_BY_SEVERITY_KT[self.turbulence_severity] * KNOT_M_S

"""Scenario files: one TOML file describes one run, seed included, and is loaded strictly.

:func:`load_scenario` reads the file (:mod:`sitl.overrides` applies ``--set``), builds the :class:`Scenario` from
its tables (:mod:`sitl.tables`, type-checked by :mod:`sitl.schema`), draws its ``[dispersion]`` from the seed and
checks it (:mod:`sitl.validation`); anything wrong is one :class:`~sitl.schema.ScenarioError` naming the field.
The objects a run is made of are built from it by :mod:`sitl.builders`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controller.graph import CommGraph
from controller.neighbours import Obstacles
from sitl.dispersion import DispersionSpec, apply_dispersion
from sitl.overrides import apply_sets, read_table
from sitl.schema import load_table
from sitl.tables import (
    AdversarySpec,
    BoundsSpec,
    DisturbanceBoundSpec,
    DisturbanceObserverSpec,
    DisturbanceSpec,
    DmpcSpec,
    GraphSpec,
    HocbfSpec,
    InputModelSpec,
    JsbsimSpec,
    KinematicSpec,
    LeaderSpec,
    LookaheadSpec,
    MavlinkSpec,
    NominalSpec,
    ObserverSpec,
    ObstacleSpec,
    PotentialFieldSpec,
    SafetySpec,
    SwarmLinkSpec,
    UavSpec,
)
from sitl.validation import validate


@dataclass(frozen=True)
class Scenario:
    name: str
    seed: int
    duration_s: float
    control_dt_s: float
    bounds: BoundsSpec
    safety: SafetySpec
    hocbf: HocbfSpec
    disturbance_bounds: DisturbanceBoundSpec
    nominal: NominalSpec
    leader: LeaderSpec
    graph: GraphSpec
    uav: tuple[UavSpec, ...]
    description: str = ""
    plant: str = "kinematic"
    method: str = "robust_hocbf"
    observer: ObserverSpec = field(default_factory=ObserverSpec)
    lookahead: LookaheadSpec = field(default_factory=LookaheadSpec)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    obstacle: tuple[ObstacleSpec, ...] = ()
    swarm_link: SwarmLinkSpec = field(default_factory=SwarmLinkSpec)
    kinematic: KinematicSpec = field(default_factory=KinematicSpec)
    jsbsim: JsbsimSpec = field(default_factory=JsbsimSpec)
    mavlink: MavlinkSpec = field(default_factory=MavlinkSpec)
    transient_s: float = 5.0
    potential_field: PotentialFieldSpec = field(default_factory=PotentialFieldSpec)
    dmpc: DmpcSpec = field(default_factory=DmpcSpec)
    adversary: AdversarySpec = field(default_factory=AdversarySpec)
    input_model: InputModelSpec | None = None
    disturbance_observer: DisturbanceObserverSpec | None = None
    dispersion: DispersionSpec = field(default_factory=DispersionSpec)

    # ---- derived objects -------------------------------------------------------------------------
    @property
    def n_uav(self) -> int:
        return len(self.uav)

    @property
    def n_ticks(self) -> int:
        return round(self.duration_s / self.control_dt_s)

    def comm_graph(self) -> CommGraph:
        return CommGraph.from_edges(self.n_uav, [tuple(e) for e in self.graph.edges], self.graph.undirected)

    def offsets_d_m(self) -> np.ndarray:
        """The paper's d_i (N, 2): minus the slot offsets."""
        return -np.array([u.slot_ned_m for u in self.uav], dtype=float)

    def initial_state(self) -> np.ndarray:
        """(N, 4): north, east, speed, course [rad]."""
        return np.array(
            [[*u.start_ned_m, u.speed_m_s, math.radians(u.course_deg)] for u in self.uav], dtype=float
        )

    def obstacles(self) -> Obstacles:
        if not self.obstacle:
            return Obstacles(np.zeros((0, 2)), np.zeros(0))
        return Obstacles(
            np.array([o.centre_ned_m for o in self.obstacle], dtype=float),
            np.array([o.radius_m + o.margin_m for o in self.obstacle], dtype=float),
        )


def load_scenario(path: str | Path, sets: Sequence[str] = ()) -> Scenario:
    """Read a scenario file, apply ``--set`` overrides (:mod:`sitl.overrides`), type-check and validate it;
    raises ScenarioError with the field named."""
    return scenario_from_table(apply_sets(read_table(path), sets))


def scenario_from_table(table: dict) -> Scenario:
    """A scenario from its parsed TOML table: type-checked, its ``[dispersion]`` drawn from the seed
    (``sitl.dispersion``), then validated; raises ScenarioError naming the field."""
    scenario = apply_dispersion(load_table(Scenario, table))
    validate(scenario)
    return scenario

"""The UDP ports of a MAVLink run: which ones it needs, and reserving them all before any process starts.

UAV i's plant endpoint listens on ``host:plant_base_port + i``; the swarm hub of the agent process whose first
UAV is i on ``host:swarm_base_port + i``.  :class:`PortReservation` binds every one of them in the supervisor
(a base of 0 first picks a free block), hands the sockets to the child processes by file descriptor, and closes
its own copies once they are started: a second run of the same scenario fails at once with one line naming the
port, and cannot take a port between a check and a bind.
"""

from __future__ import annotations

import random
import socket
from collections.abc import Sequence
from dataclasses import replace

from bridge.closing import Closing
from bridge.wire import Address, InheritedSockets, LinkError, bind_udp
from sitl.scenario import Scenario
from sitl.schema import ScenarioError
from sitl.tables import AUTO_PORT

#: Where a free block of ports is looked for when a base port is 0 (above the usual ephemeral range's start).
AUTO_PORT_RANGE = (20000, 30000)
#: How many random blocks are tried before giving up.
AUTO_PORT_TRIES = 200


def groups(n: int, per_process: int) -> list[tuple[int, ...]]:
    """UAV ids 1..n in consecutive groups of ``per_process``."""
    ids = list(range(1, n + 1))
    return [tuple(ids[k:k + per_process]) for k in range(0, n, per_process)]


def plant_address(s: Scenario, uav_id: int) -> Address:
    return s.mavlink.host, s.mavlink.plant_base_port + uav_id


def swarm_address(s: Scenario, group: Sequence[int]) -> Address:
    return s.mavlink.host, s.mavlink.swarm_base_port + group[0]


def wanted_ports(s: Scenario) -> list[tuple[str, Address]]:
    """(what, address) of every UDP port a run of ``s`` binds: plant endpoints, then swarm hubs."""
    out = [(f"mavlink.plant_base_port (UAV {i})", plant_address(s, i)) for i in range(1, s.n_uav + 1)]
    out += [(f"mavlink.swarm_base_port (agents {','.join(map(str, g))})", swarm_address(s, g))
            for g in groups(s.n_uav, s.mavlink.agents_per_process)]
    return out


class PortReservation(Closing):
    """Every port of a run bound now (``with``: released at exit).  :attr:`scenario` has the base ports filled
    in when the scenario asked for a free block; :attr:`sets` are the ``--set`` items that tell the children."""

    def __init__(self, s: Scenario, rng: random.Random | None = None) -> None:
        self._socks: dict[Address, socket.socket] = {}
        self.sets: list[str] = []
        m = s.mavlink
        try:
            if AUTO_PORT in (m.plant_base_port, m.swarm_base_port):
                s = self._pick_block(s, rng or random.Random())
            else:
                self._bind_all(s)
        except BaseException:
            self.close()
            raise
        self.scenario = s

    def _bind_all(self, s: Scenario) -> None:
        for what, addr in wanted_ports(s):
            try:
                self._socks[addr] = bind_udp(*addr)
            except LinkError as exc:
                raise ScenarioError(f"{what}: {exc}; is another run using it? (0 picks a free block)") from None

    def _pick_block(self, s: Scenario, rng: random.Random) -> Scenario:
        m, span = s.mavlink, s.n_uav + 1
        lo, hi = AUTO_PORT_RANGE
        for _ in range(AUTO_PORT_TRIES):
            base = rng.randrange(lo, hi - 2 * span)
            plant = m.plant_base_port or base
            swarm = m.swarm_base_port or (base + span if m.plant_base_port == AUTO_PORT else base)
            trial = replace(s, mavlink=replace(m, plant_base_port=plant, swarm_base_port=swarm))
            try:
                self._bind_all(trial)
            except ScenarioError:
                self.close()
                continue
            self.sets = [f"mavlink.plant_base_port={plant}", f"mavlink.swarm_base_port={swarm}"]
            return trial
        raise ScenarioError(f"mavlink.plant_base_port = 0: no free block of {span} ports found in "
                            f"{lo}..{hi} after {AUTO_PORT_TRIES} tries")

    def handed_down(self, addresses: Sequence[Address]) -> tuple[InheritedSockets, list[int]]:
        """The sockets of ``addresses`` for one child: what it adopts, and the fds to keep open for it."""
        fds = {addr: self._socks[addr].fileno() for addr in addresses}
        return InheritedSockets(fds), list(fds.values())

    def close(self) -> None:
        """Close the supervisor's copies (a child that inherited one keeps it bound); idempotent."""
        for sock in self._socks.values():
            sock.close()
        self._socks.clear()


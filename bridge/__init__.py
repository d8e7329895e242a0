"""MAVLink: the plant endpoint a ground station talks to, the agent link, the swarm link, one module per concern."""

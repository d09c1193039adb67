"""Communication and control: network interface, beacons, acoustic channel, roles, task allocation (docs/communication.md)."""

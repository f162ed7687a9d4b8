"""The ND-MPC formation daemon, a MAVLink client (issue 4; not built yet)."""

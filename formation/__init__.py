"""The ND-MPC formation daemon, a MAVLink client (issue 4). So far: the holonomic agent solver."""

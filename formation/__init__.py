"""The ND-MPC formation daemon: a MAVLink client that flies any PX4-compatible vehicles in formation.

Imports only mavfleet.logs and pymavlink (with numpy and CasADi for the solvers), so it works
unchanged against SITL vehicles and real ones.
"""

"""The suite flies strict: an exception in a vehicle's MAVLink handlers propagates (MavlinkEndpoint's
strict_handlers) instead of being answered FAILED and counted, as in production. Tests import these
instead of mavfleet.tools.formation_run's."""

from __future__ import annotations

import functools

from mavfleet.tools import formation_run

run_lockstep = functools.partial(formation_run.run_lockstep, strict_handlers=True)
lockstep_fleet = functools.partial(formation_run.lockstep_fleet, strict_handlers=True)

"""How a fleet worker's vehicles' records reach its MCAP recorder: gathered during a tick, written after it.

A vehicle hands each record (logs.recorder.RECORD_KINDS: a tuple, its kind first) to a callable during its tick; a
fleet worker's RecordBatch gathers them and writes them together after the tick. (A lockstep run hands them to
logs.recorder_process.RunRecorder, or to an McapRecorder's write.)
"""

from __future__ import annotations

Record = tuple  # logs.recorder.RECORD_KINDS


class RecordBatch:
    """Records gathered while vehicles tick (`append`), written to `recorder` (a logs.McapRecorder) by `write`."""

    def __init__(self, recorder) -> None:
        self.recorder = recorder
        self.records: list[Record] = []
        self.append = self.records.append

    def write(self) -> None:
        write = self.recorder.write
        for record in self.records:
            write(record)
        self.records.clear()

    def discard(self) -> None:
        """Drop what is waiting (its recorder is gone)."""
        self.records.clear()


def external_state_fields(truth, commands, armed: bool, mode: str) -> tuple:
    """The "state" record's fields of a vehicle another flight controller flies (sitl.hil, sitl.ardupilot_json): its
    truth (sitl.quadrotor.TruthState) and rotor commands (0..1); no setpoints, which are that controller's."""
    t = truth
    return (t.time_us, t.position_ned_m, t.velocity_ned_m_s, t.euler_rad, t.rates_frd_rad_s, t.lat_deg, t.lon_deg,
            t.alt_m, t.rotor_rpm, tuple(commands), t.on_ground, armed, mode, None, None, None)  # fmt: skip

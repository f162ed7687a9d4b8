"""MAVSDK reads the vehicle's events as it reads PX4's: the metadata over MAVLink FTP (COMPONENT_METADATA names
it), then each EVENT through it."""

from __future__ import annotations

from pathlib import Path

from mavsdk.plugins.events import Events, EventsError, LogLevel
from mavsdk.plugins.ftp import FilesystemEntry, Ftp, FtpResult

from mavfleet.autopilot.mavlink.events_metadata import EVENTS_PATH, metadata_files
from tests.interop.conftest import fleet_process
from tests.interop.test_mavsdk import Drone, wait


def test_mavsdk_shows_the_arming_events_and_downloads_their_metadata_over_ftp(tmp_path: Path) -> None:
    with fleet_process(tmp_path, "--count", "1", "--first-instance", "137", speed=5.0) as fleet:
        drone = Drone(14540 + 137)
        try:
            seen = []
            events = Events(drone.system)
            events.subscribe_events(lambda event, _: seen.append(event))
            ftp = Ftp(drone.system)
            files = metadata_files()
            listing = {e.name: e for e in ftp.list_directory("/etc/extras").entries}
            assert listing["all_events.json"].entry_type == FilesystemEntry.EntryType.FILE
            assert listing["all_events.json"].size_bytes == len(files[EVENTS_PATH])
            results = []
            ftp.download_async(EVENTS_PATH, str(tmp_path), True, lambda result, progress, _: results.append(result))
            wait(lambda: FtpResult.SUCCESS in results, fleet.wall(10), "the burst download")  # as MAVSDK reads metadata
            assert (tmp_path / "all_events.json").read_bytes() == files[EVENTS_PATH]

            wait(drone.telemetry.health_all_ok, fleet.wall(15), "health_all_ok")
            # the first report may be from before the estimates were ready; a changed one follows within 2 s
            report = wait(lambda: _report(events, can_arm=True), fleet.wall(10), "a report that the vehicle can arm")
            mode = report.current_mode_intention
            assert mode.mode_name == "Hold" and mode.can_arm_or_run
            assert [p.message for p in mode.problems] == ["No manual control input"]  # a warning: arming goes on
            problems = {p.message for p in report.all_problems}
            assert {"No offboard signal", "No valid mission available"} <= problems, report
            drone.action.arm()
            armed = wait(lambda: [e for e in seen if e.event_name == "commander_armed_by"], fleet.wall(10),
                         "MAVSDK's event 'commander_armed_by'")  # fmt: skip
            assert armed[0].message == "Armed by external command" and armed[0].event_namespace == "px4"
            assert armed[0].log_level == LogLevel.INFO and armed[0].compid == 1
            drone.action.disarm()
            disarmed = wait(lambda: [e for e in seen if e.event_name == "commander_disarmed_by"], fleet.wall(10),
                            "MAVSDK's event 'commander_disarmed_by'")  # fmt: skip
            assert disarmed[0].message == "Disarmed by external command"
        finally:
            drone.close()


def _report(events: Events, can_arm: bool):
    """MAVSDK's health and arming-check report once it says the current mode can arm (or not), else None."""
    try:
        report = events.get_health_and_arming_checks_report()
    except EventsError:  # NOT_AVAILABLE: none yet
        return None
    return report if report.current_mode_intention.can_arm_or_run == can_arm else None

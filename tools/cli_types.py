"""Argument types the command lines share: a value refused by argparse itself names its option."""

from __future__ import annotations

import argparse
import math


def positive_seconds(text: str) -> float:
    """A duration or timeout option (s): a positive, finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not 0 < value < math.inf:
        raise argparse.ArgumentTypeError(f"{text}: must be a positive number of seconds")
    return value


def foxglove_address(text: str):
    """--foxglove's HOST:PORT as logs.live_view.LiveViewSettings."""
    from mavfleet.logs.live_view import LiveViewError, LiveViewSettings

    try:
        return LiveViewSettings.parse(text)
    except LiveViewError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--foxglove ")) from None


def add_foxglove_option(ap: argparse.ArgumentParser) -> None:
    """--foxglove [HOST:PORT], for every command that records: the recording's channels served live."""
    from mavfleet.logs.live_view import DEFAULT_HOST, DEFAULT_PORT

    ap.add_argument("--foxglove", nargs="?", const=f"{DEFAULT_HOST}:{DEFAULT_PORT}", default=None,
                    type=foxglove_address, metavar="HOST:PORT",
                    help="serve the recording's channels live over Foxglove's WebSocket protocol (default "
                    f"{DEFAULT_HOST}:{DEFAULT_PORT}; in the Foxglove app: Open connection, Foxglove WebSocket, "
                    "ws://HOST:PORT), with or without --record")  # fmt: skip

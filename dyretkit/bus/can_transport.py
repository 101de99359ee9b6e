"""Frames on and off one python-can bus, and into the traffic log (.asc, .blf or candump .log).

The transport knows frames, not the protocol: `CanBus` decides what to send and what a received frame
means. Sends and log writes share one lock because a real bus receives on python-can's `Notifier` thread
while the control loop sends, and both write the same log.
"""

from __future__ import annotations

import contextlib
import copy
import gc
import logging
import os
import socket
import sys
import threading
import time
from collections.abc import Callable

import can

from dyretkit.bus.can_options import CanOptions
from dyretkit.errors import UserError
from dyretkit.fsutil import atomic_path

SEND_TIMEOUT_S = 0.005  # a full transmit queue is a failed send this tick, not a stalled control loop


def open_can(options: CanOptions) -> can.BusABC:
    """A python-can bus on the options' interface and channel; a failure is a one-line `UserError`.
    The firmware emulator's side of a lockstep run opens its bus through this too."""
    opts = dict(options.extra)
    if options.fd:
        opts["fd"] = True
        if options.data_bitrate:
            opts["data_bitrate"] = options.data_bitrate
    return construct_bus(
        lambda: can.Bus(interface=options.interface, channel=options.channel, bitrate=options.bitrate, **opts),
        (can.CanError, ValueError, ImportError, OSError, NotImplementedError),
        lambda exc: str(exc).strip().splitlines()[0] if str(exc).strip() else exc.__class__.__name__,
        options.interface, options.channel)


def construct_bus(make: Callable[[], can.BusABC], errors: tuple[type[BaseException], ...],
                  describe: Callable[[BaseException], str], interface: str, channel: object) -> can.BusABC:
    """`make()`'s bus; when it raises one of `errors`, the one-line refusal naming `interface` and
    `channel` with `describe(error)`. A bus whose constructor failed dies with the error's traceback,
    and its __del__ logs "... was not properly shut down": a second line under the refusal. It is
    collected here, with that message filtered, and nothing of the error is kept."""
    log = logging.getLogger("can.bus")
    log.addFilter(_half_made)
    try:
        try:
            return own_group_only(make(), interface)
        except errors as exc:
            why = describe(exc)
        gc.collect()
    finally:
        log.removeFilter(_half_made)
    raise UserError(f"cannot open CAN interface '{interface}' channel '{channel}': {why}{next_step(interface, channel)}")


# Linux's IP_MULTICAST_ALL / IPV6_MULTICAST_ALL (linux/in.h, linux/in6.h), absent from Python's socket module
_MULTICAST_ALL = {socket.AF_INET: (socket.IPPROTO_IP, 49), socket.AF_INET6: (socket.IPPROTO_IPV6, 29)}


def own_group_only(bus: can.BusABC, interface: str) -> can.BusABC:
    """python-can's udp_multicast binds its socket to the port on every address, and Linux then hands it the
    datagrams of every group any socket on the host joined (IP_MULTICAST_ALL is on by default): two
    emulator and runtime pairs on groups of their own (`dyret bench runtime --can` beside another bench, two
    simulated robots) heard each other's firmware, and the host faulted on the other's heartbeats
    (`firmware watchdog_hold`). Switched off, a bus hears only its own group, as a CAN bus hears only its
    wire. Elsewhere (no such option) the bus is as python-can made it."""
    if interface != "udp_multicast" or not sys.platform.startswith("linux"):
        return bus
    with socket.socket(fileno=os.dup(bus.fileno())) as sock:  # the same socket, through a descriptor of its own
        if sock.family in _MULTICAST_ALL:
            sock.setsockopt(*_MULTICAST_ALL[sock.family], 0)
    return bus


def next_step(interface: str, channel: object) -> str:
    """What to try after a bus that would not open: bring the interface up, or run the whole stack without
    hardware (the firmware emulator on python-can's in-process virtual bus)."""
    if interface == "virtual":
        return ""
    up = (f"; is it up? (ip link set {channel} up type can bitrate 1000000)"
          if interface == "socketcan" else "")
    return f"{up}; without CAN hardware: --interface virtual --emulate"


def _half_made(record: logging.LogRecord) -> bool:
    return "was not properly shut down" not in record.getMessage()


class CanTransport:
    """One python-can bus with its optional traffic log: open/close, send, receive on the caller's
    thread (`recv`) or on a `Notifier` thread (`listen`)."""

    def __init__(self, options: CanOptions):
        self.options = options
        self.bus: can.BusABC | None = None
        self.last_error = ""  # why the last send failed
        self._writer: can.Listener | None = None
        self._log_file = contextlib.ExitStack()  # the log's temp file until close renames it into place
        self._notifier: can.Notifier | None = None
        self._lock = threading.Lock()

    def open(self) -> None:
        """Open the python-can bus, then the traffic log if one is asked for; a log that cannot be created
        shuts the bus down again, so a failed open leaves no interface held. The log is written to a hidden
        temp file beside it (same suffix: python-can picks the format by it) and renamed over the path at
        close: a re-run killed midway left a torn log where the previous run's whole one had been."""
        self.bus = open_can(self.options)
        path = self.options.log_path
        if path is not None:
            try:
                tmp = self._log_file.enter_context(atomic_path(path, follow_links=True))
                self._writer = can.Logger(str(tmp))
            except BaseException as exc:
                self._log_file.__exit__(type(exc), exc, exc.__traceback__)
                self.bus.shutdown()
                self.bus = None
                raise

    def close(self) -> None:
        """Stop the notifier thread before shutting the bus it reads, then stop the traffic log under the lock
        its writer takes. Safe to call twice, and after a failed open."""
        if self._notifier is not None:
            self._notifier.stop(timeout=2.0)
            self._notifier = None
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None
        if self._writer is not None:
            with self._lock:
                self._writer.stop()
            self._writer = None
            self._log_file.close()  # the whole log, renamed into place

    @property
    def bus_off(self) -> bool:
        """The controller reports bus-off (python-can's ERROR state)."""
        return self.bus is not None and self.bus.state == can.BusState.ERROR

    @property
    def threaded(self) -> bool:
        """Frames arrive on a Notifier thread (a real bus), not through `recv`."""
        return self._notifier is not None

    def listen(self, on_frame: Callable[[can.Message], None], on_error: Callable[[Exception], None]) -> None:
        """Hand every received frame to `on_frame` on a python-can Notifier thread."""
        assert self.bus is not None
        self._notifier = can.Notifier(self.bus, [_Listener(on_frame, on_error)], timeout=0.05)

    def send(self, msg: can.Message) -> bool:
        """Send one frame (and log it); False, with `last_error` set, if the bus would not take it."""
        if self.bus is None:
            raise RuntimeError("CAN transport is not open")
        try:
            with self._lock:
                msg.timestamp = time.time()
                self.bus.send(msg, timeout=SEND_TIMEOUT_S)
                self._write_log(msg)
        except can.CanError as exc:
            self.last_error = str(exc)
            return False
        return True

    def recv(self, timeout: float) -> can.Message | None:
        """The next frame within `timeout` s, or None; python-can's CanError passes through."""
        if self.bus is None:
            return None
        return self.bus.recv(timeout)

    def log(self, msg: can.Message) -> None:
        """Log a received frame."""
        if self._writer is not None:
            with self._lock:
                self._write_log(msg)

    def _write_log(self, msg: can.Message) -> None:
        """With the lock held. BLF and ASC number channels: python-can turns a channel name's trailing
        digits into that number (a virtual channel 't-…4299971' overflows BLF's 16-bit field), so those
        formats get the frame on the writer's own channel 1; candump .log keeps the name."""
        if self._writer is None:
            return
        path = self.options.log_path
        if path is not None and path.suffix.lower() in (".blf", ".asc") and msg.channel is not None:
            msg = copy.copy(msg)
            msg.channel = None
        self._writer.on_message_received(msg)


class _Listener(can.Listener):
    def __init__(self, on_frame: Callable[[can.Message], None], on_error: Callable[[Exception], None]):
        self._on_frame = on_frame
        self._on_error = on_error

    def on_message_received(self, msg: can.Message) -> None:
        self._on_frame(msg)

    def on_error(self, exc: Exception) -> None:
        self._on_error(exc)
        time.sleep(0.05)  # a dead bus raises on every recv: do not spin

"""A node's health for /diagnostics, free of ROS: input rates and ages, the last error, timings.

A node makes one :class:`Health`, declares its inputs (:meth:`Health.watch`), calls
:meth:`Health.heard` as messages arrive, :meth:`Health.error` / :meth:`Health.warn` where it
refuses or fails, :meth:`Health.timing` (or :meth:`Health.tick`) around its work;
:func:`wipe_ros.diagnostics.publish` turns :meth:`Health.report` into a DiagnosticArray at 1 Hz.

Clocks: rates, the last error's age and timings are on this object's clock (default
``time.monotonic``, wall seconds). An input's age is the node's own number where it has one
(``age=``: e.g. ROS time minus the latest stamp, the number its staleness refusal uses), else the
wall seconds since the last :meth:`Health.heard`.

Level (diagnostic_msgs/DiagnosticStatus), the worst that applies; the message names every reason:
- STALE: a required input never arrived, or is older (or stamped further ahead) than its age limit;
- ERROR: an error (a failure, an exception, an aborted goal) within the last ``hold`` seconds;
- WARN: a warning (a refused request, a skipped input) within ``hold``, or an optional input over its limit;
- OK otherwise.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVELS = ("OK", "WARN", "ERROR", "STALE")

Limit = float | Callable[[], float] | None
"""An age limit (s): a number, a callable read at every report (a node parameter), or None (no limit)."""


class Report(NamedTuple):
    level: int
    message: str
    values: list[tuple[str, str]]
    """(key, value) pairs, in the order: inputs, last error, timings, gauges."""


@dataclass
class _Input:
    max_age: Limit
    age: Callable[[], float | None] | None
    required: bool
    arrivals: deque = field(default_factory=lambda: deque(maxlen=4096))  # clock times (s)


def _limit(value: Limit) -> float | None:
    value = value() if callable(value) else value
    return None if value is None or value <= 0 else float(value)


def _num(value: float, digits: int = 3) -> str:
    return f"{value:.{digits}f}"


class Health:
    """Health bookkeeping of one node (thread-safe). ``window``: seconds the rates and the
    per-second gauges average over; ``hold``: seconds an error (warning) keeps the level at ERROR (WARN)."""

    def __init__(self, window: float = 5.0, hold: float = 10.0, clock: Callable[[], float] = time.monotonic):
        if window <= 0 or hold < 0:
            raise ValueError(f"window must be > 0 and hold >= 0, got {window}, {hold}")
        self.window, self.hold, self.clock = float(window), float(hold), clock
        self.start = clock()
        self._lock = threading.Lock()
        self._inputs: dict[str, _Input] = {}
        self._error: tuple[float, int, str] | None = None  # (clock time, level, text)
        self._timings: dict[str, tuple[deque, list[int]]] = {}  # name -> (last samples (s), [count])
        self._ticks: dict[str, float] = {}
        self._gauges: dict[str, tuple[Callable[[], float], deque | None]] = {}

    # ---- what the node records -------------------------------------------------------------------

    def watch(
        self, topic: str, max_age: Limit = None, age: Callable[[], float | None] | None = None, required: bool = True
    ) -> None:
        """Report ``topic``'s rate and age; ``age()``: its age (s) as the node measures it (None:
        none yet; default: wall seconds since the last :meth:`heard`)."""
        with self._lock:
            self._inputs[topic] = _Input(max_age, age, required)

    def heard(self, topic: str, count: int = 1) -> None:
        """``count`` messages arrived on ``topic`` (declared with :meth:`watch`) since the last call."""
        now = self.clock()
        with self._lock:
            self._inputs[topic].arrivals.extend([now] * count)

    def wrap(self, topic: str, callback: Callable) -> Callable:
        """``callback`` that first records the message as :meth:`heard` (for create_subscription)."""

        def on_message(msg):
            self.heard(topic)
            return callback(msg)

        return on_message

    def error(self, text: str) -> None:
        """A failure: the level is ERROR for ``hold`` seconds; the text is the last error."""
        self._record(ERROR, text)

    def warn(self, text: str) -> None:
        """A refusal or a skipped input: WARN for ``hold`` seconds; the text is the last error."""
        self._record(WARN, text)

    def _record(self, level: int, text: str) -> None:
        now = self.clock()
        with self._lock:
            self._error = (now, level, str(text))

    def timing(self, name: str, seconds: float) -> None:
        """One duration (s) of ``name`` (a solve, an inference, a loop period)."""
        with self._lock:
            samples, count = self._timings.setdefault(name, (deque(maxlen=200), [0]))
            samples.append(float(seconds))
            count[0] += 1

    @contextmanager
    def timed(self, name: str):
        """``with health.timed("mask"):`` records the block's wall duration as a :meth:`timing`."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.timing(name, time.perf_counter() - t0)

    def tick(self, name: str) -> None:
        """A periodic event (a control tick): the time since the previous one is a :meth:`timing`."""
        now = self.clock()
        with self._lock:
            last, self._ticks[name] = self._ticks.get(name), now
        if last is not None:
            self.timing(name, now - last)

    def gauge(self, key: str, read: Callable[[], float], per_second: bool = False) -> None:
        """Report ``read()`` at every report; ``per_second``: its rate of change over the window
        (e.g. simulated seconds per wall second)."""
        with self._lock:
            self._gauges[key] = (read, deque() if per_second else None)

    # ---- the report ------------------------------------------------------------------------------

    def report(self) -> Report:
        """The level, the message (the reasons for the level, or ``OK``) and the key/value pairs."""
        now = self.clock()
        level, reasons, values = OK, [], []
        with self._lock:
            inputs = list(self._inputs.items())
            error = self._error
            timings = [(n, list(s), c[0]) for n, (s, c) in self._timings.items()]
            gauges = list(self._gauges.items())
        span = min(self.window, max(now - self.start, 1e-3))
        for topic, inp in inputs:
            recent = sum(1 for t in inp.arrivals if now - t <= span)
            age = inp.age() if inp.age is not None else (now - inp.arrivals[-1] if inp.arrivals else None)
            limit = _limit(inp.max_age)
            values += [
                (f"{topic} rate (Hz)", _num(recent / span, 2)),
                (f"{topic} age (s)", "none received" if age is None else _num(age)),
                (f"{topic} age limit (s)", "none" if limit is None else f"{limit:g}"),
            ]
            if limit is None:
                continue
            if age is None:
                why = f"{topic}: none received"
            elif age > limit:
                why = f"{topic}: {age:.2f} s old (limit {limit:g} s)"
            elif age < -limit:
                why = f"{topic}: stamped {-age:.2f} s ahead of the clock (limit {limit:g} s)"
            else:
                continue
            level = max(level, STALE if inp.required else WARN)
            reasons.append(why)
        if error is None:
            values += [("last error", "none"), ("last error age (s)", "none")]
        else:
            at, err_level, text = error
            values += [("last error", f"{LEVELS[err_level]}: {text}"), ("last error age (s)", _num(now - at, 1))]
            if now - at <= self.hold:
                level = max(level, err_level)
                reasons.append(f"{LEVELS[err_level].lower()} {now - at:.0f} s ago: {text}")
        for name, samples, count in timings:
            ms = 1e3 * np.asarray(samples)
            values += [
                (f"{name} last (ms)", _num(ms[-1], 1)),
                (f"{name} median (ms)", _num(float(np.median(ms)), 1)),
                (f"{name} p95 (ms)", _num(float(np.percentile(ms, 95)), 1)),
                (f"{name} count", str(count)),
            ]
        for key, (read, history) in gauges:
            values.append((key, self._gauge(read, history, now)))
        return Report(level, "; ".join(reasons) or "OK", values)

    def _gauge(self, read, history: deque | None, now: float) -> str:
        try:
            value = float(read())
        except Exception as err:  # a gauge must not break the report
            return f"unreadable: {err!r}"
        if history is None:
            return _num(value)
        history.append((now, value))
        while len(history) > 2 and now - history[0][0] > self.window:
            history.popleft()
        (t0, v0), (t1, v1) = history[0], history[-1]
        return _num((v1 - v0) / (t1 - t0)) if t1 > t0 else "n/a (one sample)"

"""The predictor's sensor intake: a thread of its own that takes the event packets and
images from DDS and hands their bytes to the engine.

rclpy's executor costs ~0.3 ms of Python per message (it rebuilds its wait set over every
entity of the node - parameter services, timers, guards - for each one), at 1 kHz of
event packets that is a third of a core, and the worker waits for the GIL behind it.
Here the two sensor subscriptions belong to :class:`IntakeGroup`, a callback group that
the executor never runs (it leaves such entities out of its wait set), and one thread
waits on a wait set of just those subscriptions and a stop guard, and drains each ready
subscription (``take`` until empty) into its callback. The subscriptions are ordinary
ones of the node: remapping, QoS overrides and the graph see them as usual.

It uses the wait-set and take calls of rclpy's C extension, as rclpy's own executor
does (pinned ROS 2 Jazzy, rclpy 7.1).
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Callable
from contextlib import ExitStack

from rclpy.callback_groups import CallbackGroup
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy

WAIT_NS = 100_000_000  # wake at least every 0.1 s to notice a shut-down context


class IntakeGroup(CallbackGroup):
    """A callback group the executor never runs: its entities are served by
    :class:`SensorIntake`."""

    def can_execute(self, entity) -> bool:
        return False

    def beginning_execution(self, entity) -> bool:
        return False

    def ending_execution(self, entity) -> None:
        pass


class SensorIntake:
    """Serve ``subscriptions`` (created with ``callback_group=group`` and ``raw=True``) on
    a thread: each message's bytes go to the subscription's callback, in arrival order
    per topic. ``log`` gets one line for a failed take (the thread goes on)."""

    def __init__(self, node, group: IntakeGroup, subscriptions: list,
                 log: Callable[[str], None]):
        self._node = node
        self._subs = list(subscriptions)
        self._log = log
        self._stopping = False
        self._stop_guard = node.create_guard_condition(lambda: None, callback_group=group)
        self._thread = threading.Thread(target=self._run, name='predictor-intake', daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 5.0) -> None:
        """End the thread (before the node's subscriptions are destroyed)."""
        self._stopping = True
        with contextlib.suppress(Exception):  # context gone: the wait times out instead
            self._stop_guard.trigger()
        if self._thread.is_alive():
            self._thread.join(timeout)

    def _run(self) -> None:
        context = self._node.context
        failures = 0
        with ExitStack() as held:  # no handle is destroyed while the thread uses it
            for sub in self._subs:
                held.enter_context(sub.handle)
            held.enter_context(self._stop_guard.handle)
            held.enter_context(context.handle)
            wait_set = _rclpy.WaitSet(len(self._subs), 1, 0, 0, 0, 0, context.handle)
            while not self._stopping and context.ok():
                wait_set.clear_entities()
                for sub in self._subs:
                    wait_set.add_subscription(sub.handle)
                wait_set.add_guard_condition(self._stop_guard.handle)
                wait_set.wait(WAIT_NS)
                if self._stopping:
                    break
                ready = wait_set.get_ready_entities('subscription')
                for sub in self._subs:
                    if sub.handle.pointer not in ready:
                        continue
                    while True:  # drain: a burst is taken in one go
                        try:
                            taken = sub.handle.take_message(sub.msg_type, True)
                        except Exception as exc:  # logged; the intake goes on
                            failures += 1
                            if failures == 1 or failures % 1000 == 0:
                                self._log(f'taking a message on {sub.topic_name} failed '
                                          f'({failures} so far): {exc}')
                            break
                        if taken is None:
                            break
                        sub.callback(taken[0])

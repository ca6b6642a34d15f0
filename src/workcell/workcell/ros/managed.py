"""The managed (lifecycle) node skeleton of the perception nodes, and the input faults every one of them reports.

``ManagedPerceptionNode`` is an rclpy ``LifecycleNode`` with the standard lifecycle_msgs services
(``~/change_state``, ``~/get_state``, ``~/get_available_states``, ``~/get_available_transitions``). A subclass
implements four hooks, each raising a WorkcellError (bad parameter, unreadable checkpoint) to refuse the transition:

- ``_configure()``: validate the parameters, load the model, create the (lifecycle) publishers and services;
- ``_activate()``: create the input subscriptions, start the worker (the publishers are enabled just before);
- ``_deactivate()``: destroy the subscriptions, stop the worker (publishing stops; the model stays loaded);
- ``_cleanup()``: destroy the publishers and services, free the model.

Shutdown runs whatever of deactivate/cleanup the current state needs (the process stays, finalized, until it is
signalled, as an rclcpp node does). A failed configure is logged, shown as ERROR on /diagnostics ("configure
failed: ...") and leaves the node unconfigured; a transition that does not exist from the current state is refused
(success false, a warning naming the available ones) instead of ending the process as rclpy would.

Parameter ``autostart`` (default true): ``start()``, called at the end of the subclass constructor, configures and
activates the node, so a plain launch gets a working node; there a failed configure raises its WorkcellError
(spin_node prints one line and exits 1, as before the node was managed).

In every state the node publishes /diagnostics (1 Hz of steady time, with the "lifecycle state"). While active:

- stale input: no frame for ``stale_after_s`` (steady time) -> WARN "stale input: no <frame> for X s", published
  at once and logged once; the next frame clears it (logged "input resumed after X s");
- time jumps: ``TimeJumpGuard`` on the frame stamps (``time_jump_back_s``) plus rclpy clock jump callbacks on the
  node's clock (use_sim_time set back, ROS time switched on or off); ``take_time_jump(stamp)`` returns the reason
  once, the subclass resets its state; logged once per jump, counted ("resets on time jumps") and shown as WARN
  "time jump: ..." for ``TIME_JUMP_WARN_S``;
- QoS mismatch: publishers and subscriptions made with ``qos_callbacks_pub`` / ``qos_callbacks_sub`` log an
  incompatible-QoS event once with the fix (workcell.ros.faults.qos_fix) and show it as WARN "incompatible QoS: ..."
  while the incompatible endpoint is in the graph.
"""

from __future__ import annotations

import gc
import threading
from typing import Any

from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.qos import QoSProfile, qos_policy_name_from_kind

from workcell.errors import ConfigError, WorkcellError
from workcell.ros.diagnostics import NodeStats, attach_diagnostics
from workcell.ros.faults import StaleInputWatch, TimeJumpGuard, qos_fix
from workcell.ros.params import check_values, declare_ranged
from workcell.ros.qos import describe_qos, qos_compatible

SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
TIME_JUMP_WARN_S = 5.0  # how long a time jump stays a warning on /diagnostics
WATCH_PERIOD_S = 0.1  # the stale-input check


class ManagedPerceptionNode(LifecycleNode):
    """Lifecycle skeleton + input-fault reporting shared by dreamup3d_perception and apex_tracker.

    node_name: the node's default name. hardware_id: the diagnostics component. input_what: what one input
    is called in the stale-input message ("RGB-D frame"). time_jump_back_s: its parameter's default.
    """

    def __init__(
        self, node_name: str, hardware_id: str, input_what: str = "frame", time_jump_back_s: float = 0.0, **kwargs: Any
    ) -> None:
        self.worker = None  # the subclass's LatestFrameWorker, made by _configure
        self._subs: list = []
        self._pubs: list = []
        self._own_services: list = []
        super().__init__(node_name, **kwargs)
        self.input_what = input_what
        self._starting = False
        self._configure_error: BaseException | None = None
        self.autostart = bool(
            self.declare_parameter(
                "autostart",
                True,
                ranged_desc("configure and activate at start (false: stay unconfigured until a lifecycle transition)"),
            ).value
        )
        stale_after = declare_ranged(
            self,
            "stale_after_s",
            1.0,
            "no input frame for this long (s) = stale input, a WARN on /diagnostics",
            0.05,
            3600.0,
        )
        back = declare_ranged(
            self,
            "time_jump_back_s",
            float(time_jump_back_s),
            "a frame stamp older than the "
            "previous one by more than this (s) resets the state (a looped bag, the clock set "
            "back)",
            0.0,
            3600.0,
        )
        self.stats = NodeStats(name=self.get_fully_qualified_name(), hardware_id=hardware_id)
        self.stale = StaleInputWatch(stale_after)
        self.time_jumps = TimeJumpGuard(back_s=back)
        self._qos_flags: dict[tuple[str, str], tuple[str, QoSProfile, str]] = {}  # (side, topic) -> (policy, qos, msg)
        self._qos_lock = threading.Lock()
        self.diagnostics = attach_diagnostics(self, self.stats, before_publish=self._before_diagnostics)
        from rclpy.clock import Clock, ClockType

        self._watch_timer = self.create_timer(
            WATCH_PERIOD_S, self._watch_input, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self._jump_handle = None
        self._register_clock_jumps()
        self._guard_change_state()
        self.add_on_set_parameters_callback(self._on_base_params)

    # --- start ------------------------------------------------------------------------------------
    def start(self) -> None:
        """Configure and activate when ``autostart`` is true (call it at the end of the subclass constructor)."""
        if not self.autostart:
            self.get_logger().info(
                "autostart is false: unconfigured, waiting for a lifecycle transition "
                f"(workcell lifecycle set {self.get_fully_qualified_name()} configure)"
            )
            return
        self._starting = True
        try:
            if self.trigger_configure() != SUCCESS:
                exc = self._configure_error
                raise exc if isinstance(exc, WorkcellError) else ConfigError(f"configure failed: {exc}")
            if self.trigger_activate() != SUCCESS:
                raise ConfigError(f"activate failed: {self._configure_error}")
        finally:
            self._starting = False

    def lifecycle_state(self) -> str:
        """The current lifecycle state's label (unconfigured, inactive, active, finalized, or a transition)."""
        return str(self._state_machine.current_state[1])

    @property
    def active(self) -> bool:
        return self.lifecycle_state() == "active"

    # --- subclass hooks -----------------------------------------------------------------------------
    def _configure(self) -> None:
        raise NotImplementedError

    def _activate(self) -> None:
        raise NotImplementedError

    def _deactivate(self) -> None:
        """Destroy the input subscriptions and stop the worker (a frame being processed finishes and publishes)."""
        for sub in self._subs:
            self.destroy_subscription(sub)
        self._subs = []
        if self.worker is not None:
            self.worker.stop(timeout_s=30.0)

    def _cleanup(self) -> None:
        """Deactivate, destroy the publishers and services (a subclass frees its model after calling this)."""
        self._deactivate()
        for pub in self._pubs:
            self.destroy_lifecycle_publisher(pub)
        for srv in self._own_services:
            self.destroy_service(srv)
        self._pubs, self._own_services = [], []
        self.worker = None

    # --- entities a transition creates -----------------------------------------------------------------
    def add_output(self, msg_type: type, topic: str, qos: QoSProfile):  # noqa: ANN201 - rclpy LifecyclePublisher
        """A lifecycle publisher (enabled while active) with the incompatible-QoS report; destroyed on cleanup."""
        pub = self.create_lifecycle_publisher(msg_type, topic, qos, event_callbacks=self.qos_callbacks_pub(topic, qos))
        self._pubs.append(pub)
        return pub

    def add_input(self, msg_type: type, topic: str, callback, qos: QoSProfile, hint: str = "") -> None:  # noqa: ANN001
        """An input subscription with the incompatible-QoS report (``hint``: the fix on our side); destroyed on
        deactivate."""
        self._subs.append(
            self.create_subscription(
                msg_type, topic, callback, qos, event_callbacks=self.qos_callbacks_sub(topic, qos, hint)
            )
        )

    def add_service(self, srv_type: type, name: str, callback) -> None:  # noqa: ANN001
        """A service that exists while configured."""
        self._own_services.append(self.create_service(srv_type, name, callback))

    # --- transitions ------------------------------------------------------------------------------------
    def _failed(self, what: str, exc: BaseException) -> TransitionCallbackReturn:
        self._configure_error = exc
        text = str(exc) if isinstance(exc, WorkcellError) else f"{type(exc).__name__}: {exc}"
        message = f"{what} failed: {text}"
        if not self._starting:  # at autostart, spin_node prints the error once
            self.get_logger().error(message)
        self.stats.set_error(message)
        self.diagnostics.publish()
        return FAILURE

    def on_configure(self, state) -> TransitionCallbackReturn:  # noqa: ANN001 - rclpy LifecycleState
        self._configure_error = None
        try:
            self._configure()
        except Exception as exc:  # noqa: BLE001 - any failure refuses the transition, reported
            self._quietly(self._cleanup)
            return self._failed("configure", exc)
        self.stats.set_error("")
        self.time_jumps.forget()
        self.get_logger().info("configured (inactive)")
        return super().on_configure(state)

    def on_activate(self, state) -> TransitionCallbackReturn:  # noqa: ANN001
        ret = super().on_activate(state)  # enables the lifecycle publishers
        if ret != SUCCESS:
            return ret
        try:
            self._activate()
        except Exception as exc:  # noqa: BLE001
            self._quietly(self._deactivate)
            super().on_deactivate(state)
            return self._failed("activate", exc)
        self.stale.reset()
        self.stats.set_error("")
        self.get_logger().info("active")
        return SUCCESS

    def on_deactivate(self, state) -> TransitionCallbackReturn:  # noqa: ANN001
        self._quietly(self._deactivate)
        self._clear_input_warnings()
        self.get_logger().info("deactivated (inactive: not publishing, model kept)")
        return super().on_deactivate(state)

    def on_cleanup(self, state) -> TransitionCallbackReturn:  # noqa: ANN001
        self._quietly(self._cleanup)
        gc.collect()
        self.get_logger().info("cleaned up (unconfigured: model freed)")
        return super().on_cleanup(state)

    def on_shutdown(self, state) -> TransitionCallbackReturn:  # noqa: ANN001
        if state.label == "active":
            self._quietly(self._deactivate)
            super().on_deactivate(state)
        if state.label in ("active", "inactive"):
            self._quietly(self._cleanup)
            gc.collect()
        self._clear_input_warnings()
        self.get_logger().info("shut down (finalized)")
        return super().on_shutdown(state)

    def on_error(self, state) -> TransitionCallbackReturn:  # noqa: ANN001
        self._quietly(self._deactivate)
        self._quietly(self._cleanup)
        return SUCCESS  # back to unconfigured

    def _quietly(self, step) -> None:  # noqa: ANN001
        try:
            step()
        except Exception as exc:  # noqa: BLE001 - releasing resources must not fail a transition
            self.get_logger().warning(f"{getattr(step, '__name__', 'step')}: {exc}")

    def _guard_change_state(self) -> None:
        """Refuse (success false) a transition that the current state does not have: rclpy's own handler raises
        RCLError for an unknown transition id, which would end the node's spin."""
        srv = getattr(self, "_service_change_state", None)
        if srv is None:
            return
        inner = srv.callback

        def guarded(request, response):  # noqa: ANN001, ANN202
            available = {int(t[0]): str(t[1]) for t in self._state_machine.available_transitions}
            label, tid = request.transition.label, int(request.transition.id)
            if (label and label not in available.values()) or (not label and tid not in available):
                self.get_logger().warning(
                    f"transition {label or tid} refused: not available from state {self.lifecycle_state()} "
                    f"(available: {', '.join(sorted(set(available.values()))) or 'none'})"
                )
                response.success = False
                return response
            return inner(request, response)

        srv.callback = guarded

    # --- parameters -------------------------------------------------------------------------------------
    def _on_base_params(self, params):  # noqa: ANN001, ANN202
        from rcl_interfaces.msg import SetParametersResult

        problem = check_values(self, params)
        if problem:
            return SetParametersResult(successful=False, reason=problem)
        for p in params:
            if p.name == "stale_after_s":
                self.stale.after_s = float(p.value)
            elif p.name == "time_jump_back_s":
                self.time_jumps.back_ns = int(round(float(p.value) * 1e9))
        return SetParametersResult(successful=True)

    # --- diagnostics and input faults ---------------------------------------------------------------
    def _before_diagnostics(self) -> None:
        self.stats.set_state(self.lifecycle_state())
        self.stats.set_value("resets on time jumps", self.time_jumps.count)
        self._recheck_qos()

    def input_arrived(self) -> None:
        """Call from the input subscription for every frame: ends a stale period."""
        gap = self.stale.arrived()
        if gap is not None:
            self.get_logger().info(f"input resumed after {gap:.1f} s without a {self.input_what}")
            self.stats.set_warning("stale", None)
            self.diagnostics.publish()

    def _watch_input(self) -> None:
        if not self.active:
            return
        silence = self.stale.check()
        if silence is not None:
            self.get_logger().warning(
                f"stale input: no {self.input_what} for {silence:.1f} s (stale_after_s {self.stale.after_s:g})"
            )
            self.stats.set_value("stale input periods", self.stale.gaps)
        if self.stale.stale:
            self.stats.set_warning("stale", f"stale input: no {self.input_what} for {self.stale.silence_s():.1f} s")
            if silence is not None:
                self.diagnostics.publish()

    def _clear_input_warnings(self) -> None:
        self.stale.reset()
        self.stats.set_warning("stale", None)

    def take_time_jump(self, stamp_ns: int) -> str | None:
        """For the worker, before a frame: the reason when the state must be reset (logged and reported here),
        else None."""
        reason = self.time_jumps.check(stamp_ns)
        if reason is not None:
            self.get_logger().info(f"time jump ({reason}): {self.reset_what}")
            self.stats.set_value("resets on time jumps", self.time_jumps.count)
            self.stats.set_value("last time jump", reason)
            self.stats.set_warning("time jump", f"time jump: {reason}; {self.reset_what}", hold_s=TIME_JUMP_WARN_S)
        return reason

    reset_what = "state reset"  # what a time jump resets, for the log ("tracks and ids reset")

    def _register_clock_jumps(self) -> None:
        from rclpy.clock import JumpThreshold
        from rclpy.duration import Duration

        back = max(self.time_jumps.back_ns, 1_000_000)  # a negative, non-zero duration
        try:
            self._jump_handle = self.get_clock().create_jump_callback(
                JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-back), on_clock_change=True),
                post_callback=self._on_clock_jump,
            )
        except Exception as exc:  # noqa: BLE001 - a clock without jump support: stamps are still checked
            self.get_logger().warning(f"no clock jump callbacks: {exc}")

    def _on_clock_jump(self, jump) -> None:  # noqa: ANN001 - rclpy.clock.TimeJump
        change = getattr(jump.clock_change, "name", str(jump.clock_change))
        reason = {
            "ROS_TIME_ACTIVATED": "ROS time switched on (use_sim_time)",
            "ROS_TIME_DEACTIVATED": "ROS time switched off (use_sim_time)",
        }.get(change)
        self.time_jumps.clock_jumped(int(jump.delta.nanoseconds), reason)

    # --- QoS ------------------------------------------------------------------------------------------
    def qos_callbacks_pub(self, topic: str, qos: QoSProfile):  # noqa: ANN201 - rclpy PublisherEventCallbacks
        """Event callbacks for a publisher of ``topic``: an incompatible subscriber is logged once, with the fix."""
        from rclpy.event_handler import PublisherEventCallbacks

        return PublisherEventCallbacks(incompatible_qos=lambda ev: self._qos_event("publisher", topic, qos, ev, ""))

    def qos_callbacks_sub(self, topic: str, qos: QoSProfile, hint: str = ""):  # noqa: ANN201
        """Event callbacks for a subscription of ``topic``; ``hint``: the fix on our side (a parameter)."""
        from rclpy.event_handler import SubscriptionEventCallbacks

        return SubscriptionEventCallbacks(
            incompatible_qos=lambda ev: self._qos_event("subscription", topic, qos, ev, hint)
        )

    def _qos_event(self, side: str, topic: str, qos: QoSProfile, event, hint: str) -> None:  # noqa: ANN001
        policy = qos_policy_name_from_kind(event.last_policy_kind)
        message = qos_fix(side, topic, policy, describe_qos(qos), hint)
        with self._qos_lock:
            known = (side, topic) in self._qos_flags
            self._qos_flags[(side, topic)] = (policy, qos, message)
            n = len(self._qos_flags)
        if not known:
            self.get_logger().warning(f"incompatible QoS: {message}")
        self.stats.set_value("incompatible QoS", message)
        self.stats.set_value("incompatible QoS topics", n)
        self.stats.set_warning(f"qos {side} {topic}", f"incompatible QoS: {message}")
        if not known:
            self.diagnostics.publish()

    def _recheck_qos(self) -> None:
        """Clear the warnings whose incompatible endpoint has left the graph (reliability/durability mismatches;
        others stay until the node restarts)."""
        with self._qos_lock:
            flags = dict(self._qos_flags)
        for (side, topic), (policy, qos, _) in flags.items():
            if policy not in ("RELIABILITY", "DURABILITY"):
                continue
            try:
                if side == "publisher":
                    still = any(
                        not qos_compatible(qos, i.qos_profile)[0] for i in self.get_subscriptions_info_by_topic(topic)
                    )
                else:
                    still = any(
                        not qos_compatible(i.qos_profile, qos)[0] for i in self.get_publishers_info_by_topic(topic)
                    )
            except Exception:  # noqa: BLE001 - the graph is best effort
                continue
            if not still:
                with self._qos_lock:
                    self._qos_flags.pop((side, topic), None)
                self.stats.set_warning(f"qos {side} {topic}", None)
                self.get_logger().info(f"incompatible QoS on {topic} resolved")

    def destroy_node(self) -> None:
        self._quietly(self._deactivate)
        if self._jump_handle is not None:
            self._quietly(self._jump_handle.unregister)
        super().destroy_node()


def ranged_desc(description: str):  # noqa: ANN201 - rcl_interfaces ParameterDescriptor
    """A plain described ParameterDescriptor."""
    from rcl_interfaces.msg import ParameterDescriptor

    return ParameterDescriptor(description=description)

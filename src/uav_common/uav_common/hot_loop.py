"""The lock-step hot loop of a node: one reused wait set for the entities on the step's path.

rclpy's SingleThreadedExecutor rebuilds its wait set from every entity of the node (parameter
services, timers, the clock subscription) and runs a Python generator for each callback, which
costs far more per message than the take itself. In lock-step the step's path is one or two
subscriptions and a service, so :func:`spin_hot` waits on those alone, in a wait set built
once, and hands the node's other entities to an executor every ``housekeeping_period`` s (at
most that latency for parameter services and timers; the hot path itself is not delayed).
rclpy's EventsExecutor is not used: in rclpy 7.1.5 its ``spin()`` / ``spin_once()`` without a
timeout busy-loops and never answers services, and its timers do not fire.
"""
from contextlib import ExitStack
import time

#: seconds between two housekeeping turns of the executor (parameter services, timers)
HOUSEKEEPING_PERIOD = 0.02


def spin_hot(node, subscriptions=(), services=(), housekeeping_period=HOUSEKEEPING_PERIOD):
    """Serve a node's hot path until its context shuts down.

    ``subscriptions``: ``(subscription, callback)`` pairs, each message taken as the
    subscription was created (raw bytes for a raw one) and passed to ``callback(msg)``;
    ``services``: ``(service, handler)`` pairs, ``handler(request, response) -> response``.
    Everything else of the node is spun by a SingleThreadedExecutor between waits. An exception
    raised by a callback propagates unless the context was shut down meanwhile (a shutdown
    race then just ends the loop).
    """
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    context = node.context
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    subs = [(s.handle, s.msg_type, bool(s.raw), cb) for s, cb in subscriptions]
    srvs = [(s, s.handle, s.srv_type.Request, s.srv_type.Response, h) for s, h in services]
    handles = [h for h, _, _, _ in subs] + [h for _, h, _, _, _ in srvs]
    wait_set = _rclpy.WaitSet(len(subs), 0, 0, 0, len(srvs), 0, context.handle)
    timeout_ns = int(housekeeping_period * 1e9)
    housekeeping_at = time.monotonic() + housekeeping_period
    try:
        while context.ok():
            with ExitStack() as held:
                for handle in handles:
                    held.enter_context(handle)
                wait_set.clear_entities()
                for handle, _, _, _ in subs:
                    wait_set.add_subscription(handle)
                for _, handle, _, _, _ in srvs:
                    wait_set.add_service(handle)
                wait_set.wait(timeout_ns)
                for i, (handle, msg_type, raw, callback) in enumerate(subs):
                    if wait_set.is_ready('subscription', i):
                        taken = handle.take_message(msg_type, raw)
                        if taken is not None:
                            callback(taken[0])
                for i, (srv, handle, request_type, response_type, handler) in enumerate(srvs):
                    if wait_set.is_ready('service', i):
                        taken = handle.service_take_request(request_type)
                        if taken is not None:
                            request, header = taken
                            srv.send_response(handler(request, response_type()), header)
            now = time.monotonic()
            if now >= housekeeping_at:
                housekeeping_at = now + housekeeping_period
                executor.spin_once(timeout_sec=0.0)
    except Exception:
        if context.ok():
            raise
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0.0)

"""``encoder_node``: both camera images of a stamp -> ``encoder/codes`` with that stamp.

Subscribes to ``camera/front/image_raw`` and ``camera/floor/image_raw`` (rgb8 64x64), pairs them
by ``header.stamp``, encodes the pair with :class:`~uav_encoder.encoder.PairEncoder` and
publishes ``uav_msgs/ImageCodes`` (front and floor codes, row-major code grid, and their
reconstruction MSE) stamped like the images. In lock-step mode the two image subscriptions
are served by :func:`uav_common.hot_loop.spin_hot` (one reused wait set; parameter services
and the summary timer between waits), in real-time mode by rclpy's executor. Optionally trains
online with the thesis rule in a worker thread (:class:`~uav_encoder.online.OnlineTrainer`);
inference never waits for it.
"""
import array
from dataclasses import fields
import sys

import numpy as np

from uav_common import topics
from uav_common.hot_loop import spin_hot
from uav_common.node_main import described, reject_unknown_parameters, run_node
from uav_encoder.config import EncoderNodeConfig, field_docs


def _make_node():
    from rcl_interfaces.msg import ParameterType
    from rclpy.node import Node
    from sensor_msgs.msg import Image
    import torch
    from uav_msgs.msg import ImageCodes

    from uav_common.qos import LOCKSTEP, sensor_qos
    from uav_encoder.checkpoint import (DEFAULT_CHECKPOINT, load_checkpoint, save_checkpoint)
    from uav_encoder.encoder import PairEncoder
    from uav_encoder.online import OnlineTrainer

    ranges = {'code_size': (0, 32), 'pending_stamps': (1, 1000), 'online_batch_size': (1, 256),
              'online_max_epochs': (1, 10000), 'online_queue_batches': (1, 100),
              'online_worker_nice': (0, 19), 'torch_threads': (1, 64),
              'online_loss_threshold': (0.0, 1.0), 'online_lr': (1e-8, 1.0),
              'log_period': (0.1, 3600.0)}
    read_write = {'log_period'}

    class EncoderNode(Node):
        def __init__(self):
            super().__init__('encoder')
            self.cfg = self._read_config()
            reject_unknown_parameters(self)
            torch.set_num_threads(self.cfg.torch_threads)
            path = self.cfg.checkpoint or str(DEFAULT_CHECKPOINT)
            model, meta = load_checkpoint(path, code_size=self.cfg.code_size or None)
            self._checkpoint_meta = meta
            self.encoder = PairEncoder(model)
            self.code_size = model.config.code_size
            self._size = model.config.image_size
            self.trainer = None
            if self.cfg.online_training:
                self.trainer = OnlineTrainer(model, self.encoder.lock,
                                             self.cfg.online_config()).start()
            # pairing state: stamp_ns -> [front msg | None, floor msg | None]
            self._pending = {}
            self.encoded = 0
            self.dropped = 0
            self.rejected = 0
            n = model.config.code_length
            self._msg = ImageCodes()
            self._msg.header.frame_id = topics.FRAME_BASE
            self._msg.code_height = self.code_size
            self._msg.code_width = self.code_size * model.config.code_channels
            self._front = array.array('f', bytes(4 * n))
            self._floor = array.array('f', bytes(4 * n))
            self._front_np = np.frombuffer(self._front, dtype=np.float32)
            self._floor_np = np.frombuffer(self._floor, dtype=np.float32)
            qos = sensor_qos(self.cfg.mode)
            self._pub = self.create_publisher(ImageCodes, topics.ENCODER_CODES, qos)
            self.image_subs = [
                self.create_subscription(Image, topic, lambda m, i=i: self._on_image(i, m), qos)
                for i, topic in enumerate((topics.CAMERA_FRONT_IMAGE, topics.CAMERA_FLOOR_IMAGE))]
            self.lockstep = self.cfg.mode == LOCKSTEP
            self.create_timer(self.cfg.log_period, self._log_summary,
                              clock=self._wall_clock())
            self.get_logger().info(
                f'encoder ready: checkpoint {path} (code {self.code_size}x{self.code_size}, '
                f'image {self._size}x{self._size}), mode {self.cfg.mode}, '
                f'online training {"on" if self.trainer else "off"}')

        def _wall_clock(self):
            from rclpy.clock import Clock, ClockType
            return Clock(clock_type=ClockType.STEADY_TIME)

        def _read_config(self):
            docs = field_docs()
            values = {}
            for f in fields(EncoderNodeConfig):
                default = f.default
                if isinstance(default, bool):
                    kind = ParameterType.PARAMETER_BOOL
                elif isinstance(default, int):
                    kind = ParameterType.PARAMETER_INTEGER
                elif isinstance(default, float):
                    kind = ParameterType.PARAMETER_DOUBLE
                else:
                    kind = ParameterType.PARAMETER_STRING
                desc = described(docs[f.name], default, ranges.get(f.name),
                                 read_only=f.name not in read_write, type=kind)
                values[f.name] = self.declare_parameter(f.name, default, desc).value
            return EncoderNodeConfig(**values)

        def _image(self, msg, which):
            s = self._size
            if msg.encoding not in ('rgb8', 'mono8') or msg.height != s or msg.width != s:
                raise ValueError(f'{which} image {msg.width}x{msg.height} {msg.encoding!r}: '
                                 f'expected {s}x{s} rgb8 or mono8')
            ch = 3 if msg.encoding == 'rgb8' else 1
            data = np.frombuffer(msg.data, dtype=np.uint8)
            if msg.step < s * ch or data.size < msg.step * s:
                raise ValueError(f'{which} image: step {msg.step} and {data.size} bytes do not '
                                 f'fit {s}x{s} {msg.encoding}')
            img = data[:msg.step * s].reshape(s, msg.step)[:, :s * ch]
            return img.reshape(s, s, 3) if ch == 3 else img

        def _on_image(self, index, msg):
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            slot = self._pending.get(stamp)
            if slot is None:
                slot = self._pending[stamp] = [None, None]
                if len(self._pending) > self.cfg.pending_stamps:
                    del self._pending[min(self._pending)]
                    self.dropped += 1
            slot[index] = msg
            if slot[0] is None or slot[1] is None:
                return
            del self._pending[stamp]
            for old in [k for k in self._pending if k < stamp]:
                del self._pending[old]  # its partner will not come: topics arrive in order
                self.dropped += 1
            try:
                front = self._image(slot[0], 'front')
                floor = self._image(slot[1], 'floor')
            except ValueError as exc:
                self.rejected += 1
                self.get_logger().error(f'stamp {stamp} ns: {exc}', throttle_duration_sec=5.0)
                return
            codes, losses = self.encoder.encode(front, floor)
            if self.trainer is not None:  # before publishing: codes out => images handed over
                try:
                    self.trainer.add(self.encoder.gray)
                except RuntimeError as exc:  # the worker died: keep encoding, stop training
                    self.get_logger().error(f'online training stopped: {exc.__cause__!r}')
                    self.trainer = None
            self._front_np[:] = codes[0]
            self._floor_np[:] = codes[1]
            m = self._msg
            m.header.stamp = slot[0].header.stamp
            m.front = self._front
            m.floor = self._floor
            m.front_loss = float(losses[0])
            m.floor_loss = float(losses[1])
            self._pub.publish(m)
            self.encoded += 1

        def _log_summary(self):
            line = (f'{self.encoded} pairs encoded, {self.dropped} unpaired images dropped, '
                    f'{self.rejected} rejected')
            if self.trainer is not None:
                st = self.trainer.stats
                line += (f'; online: {st.batches_trained} batches trained '
                         f'({st.converged} reached the loss threshold), {st.batches_dropped} '
                         f'dropped, last loss {st.last_loss:.5f}')
            self.get_logger().info(line)

        def destroy_node(self):
            if self.trainer is not None:
                try:
                    self.trainer.stop()
                except (RuntimeError, TimeoutError) as exc:
                    self.get_logger().error(f'online training: {exc!r}')
                if self.cfg.save_checkpoint:
                    extra = {'online': dict(self.trainer.stats.__dict__),
                             'base_checkpoint': self.cfg.checkpoint or str(DEFAULT_CHECKPOINT)}
                    with self.encoder.lock:
                        save_checkpoint(self.cfg.save_checkpoint, self.encoder.model, extra)
                    self.get_logger().info(f'saved checkpoint {self.cfg.save_checkpoint}')
                self.trainer = None
            self._log_summary()
            super().destroy_node()

    return EncoderNode()


def main(args=None):
    """Entry point of ``encoder_node``."""
    sys.exit(run_node(_make_node, args, spin=_spin))


def _spin(node):
    """Lock-step: both image subscriptions in the hot loop; real-time: the plain executor."""
    if node.lockstep:
        spin_hot(node, [(sub, sub.callback) for sub in node.image_subs])
    else:
        import rclpy
        rclpy.spin(node)

"""Typed configuration of the encoder node (built once from its ROS parameters). No rclpy."""
from dataclasses import dataclass, fields

from uav_encoder.online import OnlineConfig

#: stepping modes, as uav_common.qos.MODES (kept literal here: importing qos imports rclpy)
MODES = ('lockstep', 'realtime')


@dataclass(frozen=True)
class EncoderNodeConfig:
    """Parameters of ``encoder_node`` (one ROS parameter per field, same name)."""

    checkpoint: str = ''
    """Checkpoint file to load at start; '' = the one shipped with the package."""
    code_size: int = 0
    """Expected code grid side (2 = 2x2); 0 = whatever the checkpoint holds. A mismatch with the
    checkpoint is refused at start."""
    mode: str = 'lockstep'
    """'lockstep' (reliable QoS, training) or 'realtime' (best-effort sensor QoS)."""
    pending_stamps: int = 10
    """Stamps waiting for their second image at most; older ones are dropped and counted."""
    online_training: bool = False
    """Train on the incoming images with the thesis rule (worker thread, non-blocking)."""
    online_batch_size: int = 4
    """Images per online batch (each pair gives 2); thesis 4."""
    online_loss_threshold: float = 0.005
    """Stop a batch at this MSE; thesis 0.005."""
    online_max_epochs: int = 30
    """Adam steps per batch at most; thesis 30."""
    online_lr: float = 1e-3
    """Adam learning rate online; thesis 1e-3."""
    online_queue_batches: int = 2
    """Batches waiting for the trainer at most; later ones are dropped and counted."""
    online_worker_nice: int = 10
    """Niceness added to the training thread (Linux) so that inference wins the CPU."""
    save_checkpoint: str = ''
    """Write the online-trained weights here at shutdown (online_training only); '' = do not."""
    torch_threads: int = 1
    """torch intra-op threads (1: the machine is shared with the sim and the agent)."""
    log_period: float = 10.0
    """Seconds (wall) between summary log lines [s]."""

    def __post_init__(self):
        """Check values; messages name the parameter."""
        if self.mode not in MODES:
            raise ValueError(f'parameter mode={self.mode!r}: expected one of '
                             f'{MODES}')
        if self.code_size < 0:
            raise ValueError(f'parameter code_size={self.code_size}: must be >= 0')
        for name in ('pending_stamps', 'torch_threads'):
            if getattr(self, name) < 1:
                raise ValueError(f'parameter {name}={getattr(self, name)}: must be >= 1')
        self.online_config()  # validates the online_* values

    def online_config(self) -> OnlineConfig:
        """Return the :class:`OnlineConfig` of the online_* parameters."""
        try:
            return OnlineConfig(batch_size=self.online_batch_size,
                                loss_threshold=self.online_loss_threshold,
                                max_epochs=self.online_max_epochs, lr=self.online_lr,
                                queue_batches=self.online_queue_batches,
                                worker_nice=self.online_worker_nice)
        except ValueError as exc:
            raise ValueError(f'online_* parameters: {exc}') from None


def field_docs() -> dict:
    """{field name: first docstring line} for the ROS parameter descriptors."""
    import ast
    import inspect
    tree = ast.parse(inspect.getsource(EncoderNodeConfig))
    body = tree.body[0].body
    docs = {}
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) \
                and isinstance(getattr(nxt, 'value', None), ast.Constant):
            docs[node.target.id] = ' '.join(str(nxt.value.value).split())
    return {f.name: docs.get(f.name, f.name) for f in fields(EncoderNodeConfig)}

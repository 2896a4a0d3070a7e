"""The encoder in-process: camera images of a StepState -> its codes, as ``encoder_node`` does.

For the paths without the ROS graph (in-process training, ``evaluate``, the trainer's
in-process checks) of a stage that reads the image codes. Same checkpoint (the shipped
``uav_encoder/data/encoder_2x2.pt`` unless told), same :class:`uav_encoder.encoder.PairEncoder`,
same loss value (the mean of the two images' reconstruction MSE, float32) as the node and the
agent's wire decoding, so a policy sees the same numbers on either path. No rclpy.
"""
import numpy as np


class InProcessEncoder:
    """Callable ``encoder(state) -> state``: fills ``code_front``, ``code_floor``, ``code_loss``.

    A state without images (cameras off) is returned unchanged.
    """

    def __init__(self, checkpoint=''):
        """Load ``checkpoint`` ('' = the shipped 2x2 encoder)."""
        from uav_encoder.checkpoint import DEFAULT_CHECKPOINT, load_checkpoint
        from uav_encoder.encoder import PairEncoder
        model, _ = load_checkpoint(checkpoint or DEFAULT_CHECKPOINT)
        self.encoder = PairEncoder(model)

    def __call__(self, state):
        """Encode ``state``'s two images into its code fields (in place); returns ``state``."""
        if state.image_front is None or state.image_floor is None:
            return state
        codes, losses = self.encoder.encode(state.image_front, state.image_floor)
        state.code_front = np.array(codes[0], dtype=np.float32)
        state.code_floor = np.array(codes[1], dtype=np.float32)
        state.code_loss = float(np.float32((losses[0] + losses[1]) / 2))
        return state

"""Convolutional autoencoder for the two 64x64 camera images (2x2 codes).

Model, data generation, offline and online training, checkpoint I/O (pure core) and the
``encoder_node`` (``node.py``, the only module that imports rclpy).
"""

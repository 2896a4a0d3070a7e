"""Convolutional autoencoder that compresses the two 64x64 camera images to 2x2 codes: model, data generation, training, encoder node."""

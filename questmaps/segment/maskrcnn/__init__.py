"""The Mask R-CNN segmenter (torchvision): architecture (``model``), training data (``dataset``),
training (``train``), inference (``predict``), checkpoints and model cards.

Import the submodules directly; this package does not import torch on its own, so naming it
costs nothing until a network is built.
"""

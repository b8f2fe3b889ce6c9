"""Text (and, later, image) embedders behind one interface."""

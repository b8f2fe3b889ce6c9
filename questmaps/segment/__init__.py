"""Room and transition instance segmentation from the multi-channel raster."""

"""Geometric calibration of a thermal camera (heated chessboards) and the rig between a thermal and an
RGB camera from image pairs."""

"""Thermal camera models: COLMAP's models and the generic (polynomial) model, projecting and
unprojecting exactly, and the Blender camera that frames a view. Stands on base."""

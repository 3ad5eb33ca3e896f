"""The sample facade as a point cloud (generated: python -m sample_scenes.facade_points.generate)."""

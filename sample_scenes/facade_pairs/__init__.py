"""The sample facade as RGB + thermal drone pairs (generated: python -m sample_scenes.facade_pairs.generate)."""

"""From views to per-texel samples and one value per texel: pairing views, the projection engine,
edge weights, fusion, blind views, texel rasters and sizes, voxels, and a bake's checks."""

"""The twin in the world: reconstruction (pycolmap), terrain meshes, the georeference fit and the
orthomosaic grid."""

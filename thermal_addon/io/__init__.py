"""What is read and written: COLMAP models, thermal images (R-JPEG, TIFF, PNG, EXR, NPY), pose hints,
point clouds, the outputs (EXR, PNG, manifests, colour maps), JSON, and the caches of decoded frames."""

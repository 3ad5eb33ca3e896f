"""Raw sensor values to temperatures and views to one another: the probe fit, each view's offset and
shading, and the survey's harmonisation composed from them."""

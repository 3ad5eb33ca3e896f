"""Point twins: a value per point of a cloud (visibility by the cloud itself) and components on
points."""

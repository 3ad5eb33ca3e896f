"""The survey file: its schema and reader, the checks before a run, its generated docs, init from a
folder of images, and writing it back."""

"""Active thermography: a sequence's frames read as a stream and mapped to texels, and the processing
of texel-by-time stacks (TSR, lock-in)."""

"""The foundation every stage stands on: the error model, the frame conventions, the compiled
per-texel loops (numba, with numpy fallbacks) and the bundled-package probe. Imports no other stage."""

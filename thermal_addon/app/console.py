"""What the command line shows a person: our lines only, a progress bar on a terminal.

Blender, Cycles, pycolmap and the glTF exporter write to the process's stdout and stderr, from
C and C++ to the file descriptors and from Python to sys.stdout/sys.stderr (the bpy module prints
its reports, "Info: Baking map saved to internal image...", "Info: Saved copy as ...", through
Python). Unless --verbose, `quiet()` points both descriptors and both Python streams at
/dev/null for the run, and this package writes through the console's private copies of the
originals: everything it prints arrives, nothing else does.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import sys
import time

LOG_EVERY_S = 10.0  # in a log, a step that has printed nothing for this long prints where it is
_LOGGERS = ("glTFImporter", "io_scene_gltf2", "bpy")  # Python loggers that Blender add-ons write INFO to


class Console:
    """Progress, warnings and notes, on stderr. On a terminal a progress line redraws itself;
    in a log (or with --json on stdout) progress is a plain line every tenth of the work or
    LOG_EVERY_S, and at the end."""

    def __init__(self):
        self.verbose = False
        self._bar_open = False
        self._last_draw = 0.0
        self._private = {}  # "stdout"/"stderr" -> our copy of the real stream while quiet() runs
        self._logged = {}  # step -> (done, tenths done, time) of its last line in a log

    @property
    def stream(self):
        """Where progress, warnings and errors go: stderr (looked up each time: tests capture it)."""
        return self._private.get("stderr") or sys.stderr

    @property
    def out(self):
        """Where results go: stdout."""
        return self._private.get("stdout") or sys.stdout

    def _is_terminal(self) -> bool:
        try:
            return self.stream.isatty()
        except (AttributeError, ValueError):
            return False

    def line(self, text: str):
        self._close_bar()
        print(text, file=self.stream, flush=True)

    def warn(self, text: str):
        self.line(f"warning: {text}")

    def progress(self, what: str, done: int, total: int, elapsed: float):
        eta = elapsed / done * (total - done) if done else 0.0
        if not self._is_terminal():
            if self._log_due(what, done, total):
                self.line(f"{what}: {done}/{total}, {elapsed:.1f} s elapsed, ETA {eta:.1f} s")
            return
        now = time.monotonic()
        if done < total and now - self._last_draw < 0.1:
            return
        self._last_draw = now
        width = 30
        filled = int(width * done / max(total, 1))
        bar = "#" * filled + "." * (width - filled)
        self.stream.write(f"\r{what} [{bar}] {done}/{total}  {elapsed:.0f} s, ETA {eta:.0f} s ")
        self.stream.flush()
        self._bar_open = True
        if done >= total:
            self._close_bar()

    def _log_due(self, what: str, done: int, total: int) -> bool:
        """In a log, a line each time another tenth of the work is done, after LOG_EVERY_S without
        one, and at the end: a flight of a thousand views gives ten lines, not a thousand."""
        now = time.monotonic()
        tenth = 10 * done // max(total, 1)
        last = self._logged.get(what)
        if last is None or done < last[0]:  # a new run of this step
            last = (0, 0, now)
        due = done >= total or tenth > last[1] or now - last[2] >= LOG_EVERY_S
        if due:
            last = (done, tenth, now)
        self._logged[what] = last
        if done >= total:
            self._logged.pop(what, None)
        return due

    def _close_bar(self):
        if self._bar_open:
            self.stream.write("\n")
            self.stream.flush()
            self._bar_open = False


console = Console()


def _flush_c_streams():
    import ctypes

    with contextlib.suppress(Exception):
        ctypes.CDLL(None).fflush(None)


def _fileno(stream) -> int | None:
    try:
        return stream.fileno()
    except (AttributeError, ValueError, io.UnsupportedOperation):
        return None


@contextlib.contextmanager
def quiet(verbose: bool):
    """Silence what Blender and the libraries print during the block (unless verbose)."""
    console.verbose = verbose
    if verbose:
        yield
        return
    levels = {name: logging.getLogger(name).level for name in _LOGGERS}
    for name in _LOGGERS:
        logging.getLogger(name).setLevel(logging.WARNING)
    saved_fds, saved_streams = {}, {}
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd, name in ((1, "stdout"), (2, "stderr")):
            stream = getattr(sys, name)
            with contextlib.suppress(Exception):
                stream.flush()
            saved_fds[fd] = os.dup(fd)
            if _fileno(stream) == fd:  # the real stream: ours goes on through a private copy
                saved_streams[name] = stream
                console._private[name] = os.fdopen(os.dup(saved_fds[fd]), "w", buffering=1)
                setattr(sys, name, open(os.devnull, "w"))
            os.dup2(devnull, fd)
        yield
    finally:
        _flush_c_streams()  # what C buffered while silenced must go to /dev/null, not after the block
        for name, stream in saved_streams.items():
            with contextlib.suppress(Exception):
                getattr(sys, name).close()
                console._private.pop(name).close()
            setattr(sys, name, stream)
        for fd, keep in saved_fds.items():
            os.dup2(keep, fd)
            os.close(keep)
        os.close(devnull)
        for name, level in levels.items():
            logging.getLogger(name).setLevel(level)

import sys

from .base.blas_threads import serial_blas
from .base.process_memory import fewer_collections, keep_freed_memory

keep_freed_memory()  # before anything is allocated: a command is one job, then the process ends
fewer_collections()
serial_blas()  # numpy's OpenBLAS threads would spin on the cores numba, embree and Cycles work on

from .app.cli import main  # noqa: E402
from .app.process_exit import end_process  # noqa: E402

end_process(main(sys.argv[1:]))

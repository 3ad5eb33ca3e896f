import sys

from .base.process_memory import keep_freed_memory

keep_freed_memory()  # before anything is allocated: a command is one job, then the process ends

from .app.cli import main  # noqa: E402

sys.exit(main(sys.argv[1:]))

"""The console scripts ``fancy123`` and ``fancy123-eval``.

They tune the process for small CPUs (:func:`fancy123.runtime.tune_process`: OpenMP wait
policy, allocator, numba's per-user cache directory) before anything imports torch or numba,
then hand over to the command-line interfaces; Ctrl-C ends either with one line and exit code
130. The library itself never changes process-wide settings.
"""
from __future__ import annotations


def fancy123() -> None:
    from .runtime import tune_process
    tune_process()
    from .cli import main
    main()


def fancy123_eval() -> None:
    from .runtime import tune_process
    tune_process()
    from .cli import guard_interrupt
    from .eval.cli import main
    guard_interrupt(main, "fancy123-eval")

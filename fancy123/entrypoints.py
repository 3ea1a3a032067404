"""The console scripts ``fancy123`` and ``fancy123-eval``.

They tune the process for small CPUs (:func:`fancy123.runtime.tune_process`: OpenMP wait
policy, allocator) before anything imports torch, then hand over to the command-line
interfaces. The library itself never changes process-wide settings.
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
    from .eval.cli import main
    main()

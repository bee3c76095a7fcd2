"""The ``vhop`` command's entry point: the process defaults for numerics
(:mod:`vhop_env`), set here, on import, before numpy loads; a value the user set is
kept. Scripts that want the same defaults ``import vhop_cli`` first (opt-in)."""
from vhop_env import BLAS_THREAD_VARS, PROCESS_DEFAULTS, process_defaults

__all__ = ["BLAS_THREAD_VARS", "PROCESS_DEFAULTS", "process_defaults", "main"]

process_defaults()


def main(argv=None) -> int:
    from validation.cli import main as cli_main
    return cli_main(argv)

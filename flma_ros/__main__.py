"""Run any flma_ros executable as ``python -m flma_ros <exe> [args]``."""

import importlib
import sys

from flma_ros.executables import EXECUTABLES


def main(argv=None) -> int:
    """Dispatch to the executable named by the first argument."""
    argv = list(sys.argv[1:] if argv is None else argv)
    usage = 'usage: python -m flma_ros <executable> [args]\nexecutables: ' + ', '.join(EXECUTABLES)
    if not argv or argv[0] in ('-h', '--help'):
        print(usage)
        return 0 if argv else 2
    name = argv.pop(0)
    if name not in EXECUTABLES:
        print(f'flma_ros: unknown executable {name!r}; executables: '
              f'{", ".join(EXECUTABLES)}', file=sys.stderr)
        return 2
    module, function = EXECUTABLES[name].split(':')
    sys.argv = [name] + argv
    result = getattr(importlib.import_module(module), function)()
    return int(result or 0)


if __name__ == '__main__':
    sys.exit(main())

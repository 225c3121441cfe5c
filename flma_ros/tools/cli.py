"""The command-line parser every flma_ros executable uses, and how a tool ends on a closed pipe."""

import argparse
import functools
import os
import sys


class ArgumentParser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line: ``prog: message``, exit code 2."""

    def error(self, message):
        """Print one line naming the problem and exit with code 2."""
        self.exit(2, f'{self.prog}: {message} (see --help)\n')


def quiet_on_a_closed_pipe(main):
    """
    Wrap a tool's ``main(argv)``: a reader that closed stdout (``| head``) ends it, exit 1.

    No traceback: stdout goes to /dev/null so that the interpreter's last flush at exit
    does not fail again (the recipe of the Python docs, "Note on SIGPIPE").
    """
    @functools.wraps(main)
    def run(argv=None):
        try:
            result = main(argv)
            sys.stdout.flush()
            return result
        except BrokenPipeError:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            os.close(devnull)
            return 1
    return run

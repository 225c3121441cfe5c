"""The command-line parser every flma_ros executable uses."""

import argparse


class ArgumentParser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line: ``prog: message``, exit code 2."""

    def error(self, message):
        """Print one line naming the problem and exit with code 2."""
        self.exit(2, f'{self.prog}: {message} (see --help)\n')

"""
The ``design`` command: the readable report of a Design, its expressions file, and the CLI.

``print_report`` prints each step's result, summarizing expressions longer
than PRINT_LIMIT characters and writing them in full to the expressions file
(``_Expressions``); ``main`` reads the SPEC, picks the control rate (--rate,
the SPEC's, else config/flma.yaml's) and prints the report or, with --json,
``Design.report()``. The computation itself is ``flma_ros.theory.design``.
"""

import json
import math
from pathlib import Path
import sys
from typing import List, Optional

from flma_ros.theory.design import Design, design, DesignError, load_spec
from flma_ros.tools.cli import ArgumentParser, quiet_on_a_closed_pipe

DESCRIPTION = ("``design``: the paper's six-step algorithm (Theorem 1, eqs. 225-262) for any "
               'input-affine system.')
PRINT_LIMIT = 200           # characters of an expression printed in the report


class _Expressions:
    """Shows short expressions, summarizes long ones and keeps them for the expressions file."""

    def __init__(self):
        self.full = []                      # (label, text)

    def show(self, label: str, value) -> str:
        """Return the text of ``value``, or its size and operation count if it is long."""
        text = str(value.tolist() if hasattr(value, 'tolist') else value)
        if len(text) <= PRINT_LIMIT:
            return text
        self.full.append((label, text))
        import sympy
        items = list(value) if hasattr(value, '__iter__') and not isinstance(value, str) \
            else [value]
        flat = [e for item in items for e in (item if isinstance(item, (list, tuple))
                                              else [item])]
        ops = sum(sympy.count_ops(e) for e in flat)
        shape = f'{value.shape[0]}x{value.shape[1]} matrix' if hasattr(value, 'shape') \
            else f'{len(flat)} expressions'
        return f'<{shape}: {len(text):,} characters, {ops:,} operations; in the expressions file>'

    def write(self, path: Path, name: str):
        """Write every summarized expression in full."""
        with Path(path).open('w') as handle:
            handle.write(f'# design of {name}: the expressions the report summarizes\n')
            for label, text in self.full:
                handle.write(f'\n## {label}\n{text}\n')


def _step4(j_non: dict) -> str:
    if not j_non.get('checked'):
        return f"omitted ({j_non['reason'].replace(', Step 4 omitted', '')})"
    worst, holds = j_non['worst_violation'], j_non['holds']
    conditions = {'a': '(a) omega1 |eta|^2 <= J_non <= omega2 |eta|^2 (eq. 242)',
                  'b': '(b) dJ_non/deta . rho_non(t, eta, 0) <= -16 alpha_x J_non (eq. 243)',
                  'c': '(c) |dJ_non/deta| <= omega3 |eta| (eq. 244)'}
    parts = [f"{text}: {'holds' if holds[key] else 'FAILS'} (worst violation "
             f'{worst[key]:.3g})' for key, text in conditions.items()]
    return f"J_non = {j_non['J_non']}; {j_non['note']}:\n        " + '\n        '.join(parts)


def _sampled(result: Design, rate_source: str) -> List[str]:
    if not result.sampled:
        return ['sampled-data check: no control rate (SPEC rate or --rate)']
    period = result.sampled[0].period
    lines = [f'sampled every T = {period:g} s ({1 / period:g} Hz, {rate_source}), '
             'zero-order hold:']
    groups = {}
    for i, gain in enumerate(result.sampled):
        groups.setdefault((gain.continuous_gains, gain.period), []).append((i, gain))
    for members in groups.values():
        outputs = ', '.join(str(i + 1) for i, _ in members)
        gain = members[0][1]
        which = f"output{'s' if len(members) > 1 else ''} {outputs}"
        if len(gain.continuous_gains) == 1:
            k, exact = gain.continuous_gains[0], gain.exact_gains[0]
            verdict = 'stable' if gain.stable else 'UNSTABLE'
            lines.append(f'{which}: the continuous gain alpha/eps = {k:g} 1/s is {verdict} at '
                         f'this rate (held-loop pole {1 - k * period:.4g}, |z| < 1 needed); '
                         f'the exact sampled-data gain (1 - exp(-alpha T / eps)) / T = '
                         f'{exact:.6g} 1/s puts it at exp(-alpha T / eps) = '
                         f'{gain.exact_poles[0].real:.4g}')
        else:
            verdict = 'stable' if gain.stable else 'UNSTABLE'
            lines.append(f'{which}: the continuous gains eps^(k-d) alpha_(k+1) = '
                         f'{[float(f"{k:.6g}") for k in gain.continuous_gains]} are {verdict} '
                         f'at this rate (spectral radius {gain.continuous_radius:.4g}); the '
                         'exact sampled-data gains '
                         f'{[float(f"{k:.6g}") for k in gain.exact_gains]} put the poles at '
                         'exp(lambda_i T)')
    return lines


def print_report(name: str, result: Design, out=None, expressions: Optional[Path] = None,
                 rate_source: str = 'from the SPEC') -> Optional[Path]:
    """
    Print the readable report; long expressions are summarized.

    The summarized expressions are written in full to ``expressions``
    (default ``<SPEC name>_expressions.txt`` in the current directory),
    whose path is returned; None when nothing was summarized.
    """
    out = out or sys.stdout
    shown = _Expressions()
    r = result.report()
    print(f'design of {name}', file=out)
    print(f"Step 1: relative degrees {r['step1']['relative_degrees']}; "
          f"A = {shown.show('Step 1: decoupling matrix A (eq. 233)', result.decoupling_matrix)}"
          f"; nonsingular {r['step1']['nonsingular']}", file=out)
    print(f"Step 2: xi = {shown.show('Step 2: xi (eq. 236)', result.xi)}; eta = "
          f"{shown.show('Step 2: eta (eq. 237)', result.eta)}; {r['step2']['involutive']}",
          file=out)
    print(f"Step 3: P = {shown.show('Step 3: P (eq. 178)', r['step3']['lyapunov'])}", file=out)
    print(f"Step 4: {_step4(r['step4'])}", file=out)
    th = r['step5']
    print(f"Step 5: H11 = {th['H11']:.4g}, H12 = {th['H12']:.4g}, H22 = {th['H22']:.4g}, "
          f"T = {th['T']:.4g}, T2 = {th['T2']:.4g}, rate = {th['rate']:.4g}, radius = "
          f"{th['radius']}: {th['verdict']}", file=out)
    law = [line for line in result.law if not line.startswith(('A = ', 'u_b = ', 'u_v = '))]
    law += [f"A = {shown.show('Step 6: A (eq. 233)', result.decoupling_matrix)}",
            f"u_b = {shown.show('Step 6: u_b (eq. 246)', result.u_b)}",
            f"u_v = {shown.show('Step 6: u_v (eq. 248)', result.u_v)}"]
    law = ['u = ' + shown.show('Step 6: u', line[4:]) if line.startswith('u = ') and
           'A(x)' not in line else line for line in law]
    print('Step 6: ' + '\n        '.join(law + _sampled(result, rate_source)), file=out)
    if not shown.full:
        return None
    path = Path(expressions) if expressions else Path(f'{Path(name).stem}_expressions.txt')
    shown.write(path, name)
    print(f'full expressions: {path}', file=out)
    return path


def _positive(text: str) -> float:
    import argparse
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected a number of Hz, got {text!r}') from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'expected a positive number of Hz, got {text!r}')
    return value


def _default_rate():
    """Return (rate, source): the loop's ``rate`` of config/flma.yaml (the settings layer)."""
    from flma_ros.params import LoopSettings
    return LoopSettings.default().rate, 'the rate of config/flma.yaml'


def _parser():
    parser = ArgumentParser(prog='design', description=DESCRIPTION)
    parser.add_argument('spec', help='SPEC file (.yaml or .py)')
    parser.add_argument('--json', action='store_true', help='print one JSON document')
    parser.add_argument('--rate', type=_positive, default=None, metavar='HZ',
                        help="control rate for Step 6's sampled-data check (default: the "
                             "SPEC's rate, else the packaged config/flma.yaml's)")
    parser.add_argument('--expressions', type=Path, default=None, metavar='FILE',
                        help='where the report writes the expressions it summarizes '
                             '(default: <SPEC name>_expressions.txt)')
    return parser


@quiet_on_a_closed_pipe
def main(argv=None) -> int:
    """Run ``design``."""
    args = _parser().parse_args(argv)
    try:
        spec = load_spec(args.spec)
        if args.rate is not None:
            rate, source = args.rate, '--rate'
        elif spec.get('rate') is not None:
            rate, source = None, "the SPEC's rate"
        else:
            rate, source = _default_rate()
        result = design(spec, rate=rate)
        if args.json:
            print(json.dumps(result.report(), indent=2, default=str))
        else:
            print_report(args.spec, result, expressions=args.expressions, rate_source=source)
    except DesignError as exc:
        print(f'design: {exc}', file=sys.stderr)
        return 1
    except OSError as exc:
        print(f'design: cannot write the expressions file: {exc}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""
``reproduce``: regenerate the paper's results and check each of its claims.

Every scenario of Figs. 2-6 and 11-14 (10 s, x(0) of eq. 160) runs twice: the
continuous-time closed loop (the law evaluated inside the integrator, as the
paper states it) and the controller sampled at the configured rate with
zero-order hold (the printed gain in its exact sampled-data form). Also:
Example 2 (Fig. 15) and its eps family, model uncertainty (theta_un), the
bounds of Theorem 1's proof, a sliding-mode chattering reference, Monte Carlo
runs over a box of initial states and Theorem 1 from its formulas for both of
the paper's k(eps). Against plants the controller does not know (MuJoCo): the
FLMA with damping, friction, armature and a 100 N m torque cap (key ``mujoco``
of results.json), and arm7 tracking a sinusoid. Writes PNG figures, REPORT.md
("paper claims vs measured") and results.json to ``--out``; ``--json`` prints
the JSON document to stdout.

The package, module by module:

- ``scenarios``: the configuration (``Setup``), the scenarios of Figs. 2-6 and 11-14 and
  their metrics (chattering included), continuous and sampled, and the model-uncertainty
  runs (theta_un).
- ``unknown_plants``: the plants the controller does not know: the MuJoCo FLMA (damping,
  friction, armature, the torque cap and its saturation) and arm7; results.json's
  ``mujoco`` entry.
- ``theory_checks``: Theorem 1 from its formulas, the bounds of its proof against the runs,
  the rate of eq. (260), the Monte Carlo box, the printed gain under zero-order hold and
  Example 2 with its eps family.
- ``build``: runs everything into the JSON document, with its provenance (the git commit).
- ``robustness``: every controller with one period of delay, velocity noise and an equal
  torque limit; the delay stability boundary per eps (theory and measured); the baselines'
  gain sweeps (results.json's ``robustness``).
- ``guarantees``: what Theorem 1 guarantees apart from what the runs show: the noise terms
  of its bounds over eps, the ceiling T T2 <= 2, the bounds as functions of time, the ISS
  runs of Definition 2 (i) (results.json's ``guarantees``).
- ``claims_audit``: the verdict table with observed and guaranteed apart, and the rows of
  issue 26; ``report_audit``: their sections of REPORT.md.
- ``claims``: the verdict rows (claim, paper, measured, verdict), one function per claim
  group, and the number formats they use.
- ``report``: REPORT.md and the README's results block, from the JSON document only.
- ``figures``: the PNG figures, one function per figure.
- ``cli``: the command line (``python -m flma_ros reproduce``).
"""

from flma_ros.tools.reproduce.cli import main
from flma_ros.tools.reproduce.figures import write_figures
from flma_ros.tools.reproduce.report import readme_table, write_report
from flma_ros.tools.reproduce.scenarios import run_scenarios, run_uncertainty, SCENARIOS, Setup
from flma_ros.tools.reproduce.theory_checks import (bounds_check, example2_results,
                                                    monte_carlo, sampled_data_check,
                                                    theorem_block)
from flma_ros.tools.reproduce.unknown_plants import (MUJOCO_SCENARIOS, run_arm7,
                                                     run_mujoco_flma, run_offset_term)

__all__ = ['bounds_check', 'example2_results', 'main', 'monte_carlo', 'MUJOCO_SCENARIOS',
           'readme_table', 'run_arm7', 'run_mujoco_flma', 'run_offset_term', 'run_scenarios',
           'run_uncertainty',
           'sampled_data_check', 'SCENARIOS', 'Setup', 'theorem_block', 'write_figures',
           'write_report']

"""
The segments of a run whose controller settings changed: one run per settings version.

The monitor records every version of the latched /flma/controller_settings,
logged at the stamp of the newest state it had; ``flma_ros.bag.reader`` gives
each version the time of the first state recorded after it
(``Run.settings_versions``; the first version holds from the run's start).
``split`` cuts the run at those times into runs of their own, each with the
settings of its version over the bag's metadata, so that each segment is
analysed with its own label, Theorem 1 and attractor (``compute``).
"""

import dataclasses
import json
from typing import List, Tuple

from flma_ros.bag.metadata import BagSettings, CUSTOM_KEY, parse_settings
from flma_ros.bag.reader import Run, SettingsVersion
import numpy as np


def version_settings(run: Run, version: SettingsVersion) -> BagSettings:
    """Return the bag's settings as they were under ``version`` (checked as the metadata is)."""
    # the metadata holds the last version and the monitor's own keys: only the latter carry
    # over to another version (a PD segment has no Theorem 1 of the law after it)
    last = run.settings_versions[-1].settings if run.settings_versions else {}
    values = {k: v for k, v in run.settings.values.items() if k not in last}
    values.update(version.settings)
    target = version.settings.get('target')
    if target is not None:
        values['output'] = target            # what the controller tracked in this segment
    settings, _ = parse_settings({CUSTOM_KEY: json.dumps(values)})
    return settings


def cut(run: Run, keep: np.ndarray, settings: BagSettings,
        version: SettingsVersion) -> Run:
    """Return the states ``keep`` of ``run`` as a run of their own, with ``settings``."""
    torques = run.torques
    t = run.t[keep]
    if torques is not None:
        chosen = (torques.t >= t[0]) & (torques.t <= t[-1])
        torques = torques._replace(t=torques.t[chosen], values=torques.values[chosen],
                                   per_state=torques.per_state[keep])
    gaps = tuple(g for g in run.gaps if t[0] <= g.after < t[-1])
    return dataclasses.replace(run, stamps=run.stamps[keep], t=t, q=run.q[keep],
                               qd=run.qd[keep], effort=run.effort[keep], torques=torques,
                               settings=settings, gaps=gaps, window=(float(t[0]), float(t[-1])),
                               settings_versions=(version,), notes=(), damage=())


def split(run: Run) -> Tuple[List[Run], List[str]]:
    """Return the run's segments (one per settings version with 2 states or more) and notes."""
    versions = run.settings_versions
    parts, notes = [], []
    for n, version in enumerate(versions):
        end = versions[n + 1].t if n + 1 < len(versions) else np.inf
        keep = (run.t >= version.t) & (run.t < end)
        if keep.sum() < 2:
            if np.isfinite(version.t) and version.t <= run.window[1]:
                notes.append(f'settings version {n + 1} holds {int(keep.sum())} state(s) of '
                             'the window: no segment')
            continue
        parts.append(cut(run, keep, version_settings(run, version), version))
    return parts, notes

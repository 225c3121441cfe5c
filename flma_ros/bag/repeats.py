"""The states of a bag that repeat the stamp before them: a resend, or damage."""

import numpy as np


def drop_repeats(arrays, notes: list, damage: list):
    """
    Return (stamps, log, q, qd, effort) without the states that repeat the stamp before.

    One equal to the first of its stamp is a lockstep plant's resend (a note);
    one with other values is damage. The first of each stamp is kept.
    """
    stamps = arrays[0]
    keep = np.concatenate([[True], np.diff(stamps) != 0]) if stamps.size else np.zeros(0, bool)
    if keep.all():
        return arrays
    first = np.nonzero(keep)[0][np.cumsum(keep) - 1]
    same = np.ones(keep.size, bool)
    for values in arrays[2:]:
        same &= ((values == values[first]) | (np.isnan(values) & np.isnan(values[first]))) \
            .all(axis=1)
    resent, other = int((~keep & same).sum()), int((~keep & ~same).sum())
    if resent:
        notes.append(f'{resent} states repeat the one before, stamp and values (a lockstep '
                     "plant's resend): dropped")
    if other:
        damage.append(f'{other} states repeat the stamp of the one before with other values: '
                      'kept the first')
    return tuple(values[keep] for values in arrays)

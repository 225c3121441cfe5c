"""
What ``control_node`` runs, built from its settings: the plant's part, the controller's, the law.

The plant's part is ``flma_ros.sim.setup.plant_setup``'s, the controller's
``flma_ros.control.setup.controller_setup``'s (given the controller node's
own settings, so that what it describes is what a controller node with the
same parameters publishes), and the cycle's law is made of them. After a
change, the part whose settings did not change is kept (the same engine, the
same controller).
"""

from typing import NamedTuple, Optional

from flma_ros.control.setup import controller_setup, ControllerSetup
from flma_ros.loop.cycle import CycleLaw
from flma_ros.params import ControllerNodeSettings, ControlNodeSettings, PlantNodeSettings
from flma_ros.sim.setup import plant_setup, PlantSetup


class ControlSetup(NamedTuple):
    """The plant's and the controller's parts, and the cycle's law."""

    settings: ControlNodeSettings
    plant: PlantSetup
    control: ControllerSetup
    law: CycleLaw


def part(settings, cls):
    """
    Return the settings of the node class ``cls`` that ``settings`` hold.

    What control_node does not declare (the controller node's trajectories and its
    lifecycle) keeps the packaged defaults.
    """
    specs = cls.specs()
    values = cls.default().flat()
    values.update((name, v) for name, v in settings.flat().items() if name in specs)
    return cls.from_flat(values)


def control_setup(settings: ControlNodeSettings,
                  previous: Optional[ControlSetup] = None) -> ControlSetup:
    """
    Return what ``settings`` describe, keeping the parts of ``previous`` they do not change.

    Raises
    ------
    ValueError
        One line naming what the settings cannot give.

    """
    def unchanged(cls) -> bool:
        return previous is not None and part(settings, cls) == part(previous.settings, cls)

    plant = previous.plant if unchanged(PlantNodeSettings) else plant_setup(settings)
    control = previous.control if unchanged(ControllerNodeSettings) else \
        controller_setup(part(settings, ControllerNodeSettings))
    loop = settings.loop
    return ControlSetup(settings, plant, control, CycleLaw(
        control.controller, control.reference, control.effort_limit, plant.n_steps,
        loop.max_speed, loop.max_position))

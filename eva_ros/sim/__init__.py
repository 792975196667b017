"""Synthetic ball throws written as the drone's drivers record them: physics, scene, sensors, bags.

Geometry and conventions: ``docs/simulator.md``.
"""

from eva_ros._exports import lazy_exports

__all__, __getattr__ = lazy_exports(__name__, {
    'SimConfig': 'scenario', 'Scenario': 'scenario', 'sample_scenario': 'scenario',
    'simulate': 'recording', 'write_bag': 'bagio', 'read_poses': 'bagio',
})

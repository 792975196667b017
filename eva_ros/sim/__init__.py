"""Synthetic ball-throw recordings: physics, scene, event and RGB sensors, bag writer.

Pure core (numpy, numba, opencv); no rclpy. Geometry and conventions:
``docs/simulator.md``. Entry points: :func:`eva_ros.sim.scenario.sample_scenario`,
:func:`eva_ros.sim.recording.simulate`, :func:`eva_ros.sim.bagio.write_bag`.
"""

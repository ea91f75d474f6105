"""The simulation core: scenes, the bed's geometry, the drive, the gas, the world, the measurement, the model.

Nothing in this folder imports pygame or matplotlib (a test imports every module here and checks), so
headless runs, sweeps and benchmarks never pay for them. Rendering and plots live in
:mod:`sandbox.show`, studies built from many runs in :mod:`sandbox.studies`.
"""

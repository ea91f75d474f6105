"""sandbox: a 2D rigid-body shaken box that shows and measures reverse buoyancy.

The simulation core (:mod:`sandbox.world`, :mod:`sandbox.experiment`) imports neither pygame nor
matplotlib; rendering, video and plots are adapters around it.
"""

__version__ = "0.1.0"

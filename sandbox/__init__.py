"""sandbox: a 2D rigid-body shaken box that shows and measures reverse buoyancy.

The simulation core (:mod:`sandbox.core`) imports neither pygame nor
matplotlib; rendering, video and plots (:mod:`sandbox.show`) are adapters around it.
"""

__version__ = "0.1.0"

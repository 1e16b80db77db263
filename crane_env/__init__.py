"""crane_env: flexible multibody model and Gymnasium environments of self-erecting tower cranes.

The model follows Rauscher & Sawodny's flexible multibody description of a
bottom-slewing (self-erecting) tower crane: a tower of two rigid bodies with an
elastic spherical joint, a jib with a radial spring and Ritz-discretised
slewing bending, and a double pendulum for hook and payload, driven by
prescribed slewing, trolley and hoist accelerations.

Main entry points:

* :func:`crane_env.structure.load_parameters`: data sheet -> model parameters.
* :class:`crane_env.model.CraneModel`: compiled simulation of one crane;
  :class:`crane_env.model.BatchModel` for N cranes in one call.
"""

from crane_env.parameters import CraneParameters, DriveLimits, OperatingPoint

__version__ = "0.1.0"

__all__ = ["CraneParameters", "DriveLimits", "OperatingPoint", "__version__"]

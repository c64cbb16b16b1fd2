"""The robust quadrotor configuration (``config="robust"``, the quadrotor's default): a braking
certificate checked one step ahead, in one module per job.

- :mod:`dobcbf.robust.params`: ``RobustParams`` (the certificate's design) and
  ``DisturbanceClass`` (what it is certified for);
- :mod:`dobcbf.robust.certificate`: ``BrakingCertificate``, ``W(x)`` and the worst-case
  successor of a batch of states or boxes (numpy);
- :mod:`dobcbf.robust.point`: ``PointCertificate``, the same for one state in floats;
- :mod:`dobcbf.robust.search`: the input search (candidates, refinement, bisection),
  ``filter_inputs`` for a batch;
- :mod:`dobcbf.robust.loop`: the loop as deployed, ``DeployedLoop`` and ``DeployedBoxes``;
- :mod:`dobcbf.robust.filter`: ``RobustQuadrotorFilter`` and the factory ``robust_filter``;
- :mod:`dobcbf.robust.sampling`: ``sample_certified_states``.
"""

from dobcbf.robust.certificate import BrakingCertificate
from dobcbf.robust.filter import MONITOR_WINDOW, RobustQuadrotorFilter, robust_filter
from dobcbf.robust.loop import DeployedBoxes, DeployedLoop
from dobcbf.robust.params import DisturbanceClass, RobustParams
from dobcbf.robust.point import PointCertificate
from dobcbf.robust.sampling import sample_certified_states
from dobcbf.robust.search import LOOKAHEAD_FAIL, candidate_inputs, filter_inputs

__all__ = [
    "LOOKAHEAD_FAIL",
    "MONITOR_WINDOW",
    "BrakingCertificate",
    "DeployedBoxes",
    "DeployedLoop",
    "DisturbanceClass",
    "PointCertificate",
    "RobustParams",
    "RobustQuadrotorFilter",
    "candidate_inputs",
    "filter_inputs",
    "robust_filter",
    "sample_certified_states",
]

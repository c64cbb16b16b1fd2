"""dobcbf.sim.experiments: the paper's experiments reproduced (``dobcbf reproduce``).

``protocol`` holds the protocols as data, ``jobs`` runs the training jobs in parallel, ``analysis``
and ``figures`` turn the runs' CSVs into the tables and figures, ``goal_reach`` evaluates the saved
unicycle policies, and ``reproduce`` ties them together.
"""

"""dobcbf.sim.rl: SAC training with the safety filter in the loop; evaluation of saved policies.

``train`` runs one training (``dobcbf train``), ``safe_sac`` is the SAC that learns from the
applied command, ``episode_log`` writes the per-episode CSV, ``evaluate`` rolls out saved policies
(``dobcbf eval``).
"""

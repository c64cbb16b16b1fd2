"""dobcbf.sim: gymnasium environments, safe-RL training, experiments and the plant stub."""

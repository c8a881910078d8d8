"""Expert locomotion policies for offline data collection: the ant SAC expert that OGBench's antmaze datasets need.

- :mod:`gcrl_hpo.expert.envs`: OGBench's directional ant task with per-member random streams;
- :mod:`gcrl_hpo.expert.replay`: a replay slice per member;
- :mod:`gcrl_hpo.expert.train_online`: the online SAC loop, K seeds as batched members, keeping the best;
- :mod:`gcrl_hpo.expert.policy`: expert files (safetensors + JSON, sha256-verified) and the NumPy policy that
  collects data.
"""

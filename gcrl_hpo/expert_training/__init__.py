"""Training the ant SAC expert that OGBench's antmaze datasets need (``gcrl-hpo data expert train``).

- :mod:`gcrl_hpo.expert_training.envs`: OGBench's directional ant task with per-member random streams;
- :mod:`gcrl_hpo.expert_training.replay`: a replay slice per member;
- :mod:`gcrl_hpo.expert_training.train_online`: the online SAC loop, K seeds as batched members;
- :mod:`gcrl_hpo.expert_training.ant_expert`: training the ant expert with it and writing the best member's file.

The trained expert's files and the NumPy policy that collects data are in :mod:`gcrl_hpo.expert`.
"""

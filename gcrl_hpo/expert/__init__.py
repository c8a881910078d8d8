"""Expert locomotion policies for offline data collection: the ant expert files (safetensors + JSON, sha256-verified)
and the NumPy policy that collects data (:mod:`gcrl_hpo.expert.policy`). Training one is
:mod:`gcrl_hpo.expert_training`.
"""

"""The agents (GCIQL, GCIVL, QRL, CRL) as batched members, each with an AWR or (not GCIVL) a DDPG+BC extractor.

* :mod:`gcrl_hpo.agents.config` — names, :class:`~gcrl_hpo.agents.config.AgentConfig` and its defaults, precisions
  (no torch);
* :mod:`gcrl_hpo.agents.registry` — ``make_agent`` / ``agent_class`` / ``AGENTS``;
* one module per agent (:mod:`~gcrl_hpo.agents.gciql`, :mod:`~gcrl_hpo.agents.gcivl`, :mod:`~gcrl_hpo.agents.qrl`,
  :mod:`~gcrl_hpo.agents.crl`) over the shared :mod:`~gcrl_hpo.agents.base`, :mod:`~gcrl_hpo.agents.nn`,
  :mod:`~gcrl_hpo.agents.params`, the extractors (:mod:`~gcrl_hpo.agents.awr`, :mod:`~gcrl_hpo.agents.ddpgbc`) and
  the optimiser (:mod:`~gcrl_hpo.agents.optim`).
"""

"""What a landscape is: its spec (identity and execution), the Sobol design, its axes, phases and numerics revisions.

Import from the modules (importing this package loads none of them):

* :mod:`gcrl_hpo.landscape.spec` — ``load_spec(path)`` / ``spec_from_dict(data)`` validate a spec into a
  :class:`~gcrl_hpo.landscape.spec.LandscapeSpec`;
* :mod:`gcrl_hpo.landscape.design` — ``landscape_design(spec)`` draws its configuration set C;
* :mod:`gcrl_hpo.landscape.axes` — the searchable fields and how a configuration's values enter an agent config;
* :mod:`gcrl_hpo.landscape.phases` — the paper's phase steps and the calibration rule; ``spec.phases.end_steps(...)``
  gives the phase end steps t_ls(i);
* :mod:`gcrl_hpo.landscape.numerics` — the revisions of what the code computes;
* :mod:`gcrl_hpo.landscape.execution` — identity vs execution, and this machine's execution settings.
"""

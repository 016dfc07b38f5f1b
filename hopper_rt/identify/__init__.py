"""``hopper-rt identify``: the sim's plant parameters fitted to a rig's recorded logs, so the
sim becomes a twin of that rig (docs/identify.md).

- :mod:`~hopper_rt.identify.parameters`: the candidates, their bounds and priors;
- :mod:`~hopper_rt.identify.recording`: a log as arrays, cut into hop segments with the
  state each starts from;
- :mod:`~hopper_rt.identify.simulate`: the executor's task, the sim restarted at a
  segment's start and driven by its recorded commands;
- :mod:`~hopper_rt.identify.residuals`: what is minimised;
- :mod:`~hopper_rt.identify.fit`: least squares, the Jacobian in parallel, identifiability;
- :mod:`~hopper_rt.identify.procedure`: the whole procedure and its result;
- :mod:`~hopper_rt.identify.report`, :mod:`~hopper_rt.identify.plot`: the twin's TOML, the
  report, the figure.
"""

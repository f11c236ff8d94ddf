"""The linear residual agent: a law fitted in the compiled loop, run without torch.

- :mod:`agents.linear.fit`: the in-loop Gauss-Newton fit of a
  :class:`baselines.LinearResidual`;
- :mod:`agents.linear.agent`: the agent (base and law) and its file, ``linear.json``;
- :mod:`agents.linear.train`: ``ztt train --algo linear``: fit, validate, write.

Nothing here imports torch or stable-baselines3.
"""

"""Gymnasium environments of puma-gym.

* :mod:`puma_gym.envs.puma560_avoid`: ``Puma560AvoidEnv``, the environment behind every id
  in :data:`puma_gym.ENV_IDS` (its class docstring is the documentation page);
* :mod:`puma_gym.envs.config`: ``EnvConfig``, its keyword arguments validated once (the
  single and the batched env build from one);
* :mod:`puma_gym.envs.scenario`: ``ScenarioSampler``, the per-episode obstacle, payload and
  mismatch draws, and where an obstacle may be placed;
* :mod:`puma_gym.envs.observation`: the observation layout, its scales and decoder;
* :mod:`puma_gym.envs.measure`: the measurement of a state, the reward terms and the info;
* :mod:`puma_gym.envs.batched`: ``BatchedPuma560AvoidEnv``, N envs stepped as one batch;
* :mod:`puma_gym.envs.rendering`: offscreen / viewer rendering of the scene.

Importing this package imports no simulator; the modules are imported on use.
"""

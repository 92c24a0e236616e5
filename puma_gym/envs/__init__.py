"""Gymnasium environments of puma-gym.

* :mod:`puma_gym.envs.puma560_avoid`: ``Puma560AvoidEnv``, the environment behind every id
  in :data:`puma_gym.ENV_IDS` (its class docstring is the documentation page);
* :mod:`puma_gym.envs.rendering`: offscreen / viewer rendering of the scene.

Importing this package imports no simulator; the modules are imported on use.
"""

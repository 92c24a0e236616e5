"""``make bench`` / ``python -m benchmarks``: the cost of one inner step, in one table.

Every figure comes from the same run (same process, same machine state) and is also given
as a ratio to the bare ``mj_step`` of the project's own MJCF model (RK4, as shipped). Each
figure is the median of repeated timed runs (blocks of consecutive steps), after an
untimed warm-up (JIT compilation, caches). Nothing here asserts a speed: the tests check
correctness, this command reports performance.

Rows (each one guarded: a missing piece prints ``n/a`` and the reason):

* bare ``mj_step`` (project model RK4, and Euler / implicitfast for reference);
* plant step per backend (MuJoCo with friction and payload, analytic RK4);
* reference generation (thesis and CLIK modes), one controller step per controller, one
  avoidance call per method, on states recorded along a closed-loop thesis episode;
* the inner step (plant + reference + controller + avoidance) for every controller x
  avoidance method, closed loop on the MuJoCo plant, numpy reference path and fast path;
* ``env.step`` in torque and self-motion modes; a vector env at N = 1, 8, 64 (aggregate
  inner steps per second); Gymnasium's Reacher-v5 step as a peer reference.
"""

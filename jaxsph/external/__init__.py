"""Other SPH codes under the suite's checks (``docs/validating-your-code.md``).

- `command`: the ``--engine-cmd`` template, running it, finding its snapshots;
- `match`: which built-in case a snapshot or IC file is, and matching particles by id;
- `precision`: the precision model that sets the tolerances for a code's precision and
  h tolerance;
- `onestep`: one step from the ICs against the oracle's identical step, localised to the
  density or force loop;
- `freerun`: a run to the case's end time against the oracle's own run and the gates.
"""

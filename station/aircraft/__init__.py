"""The aircraft alone, in its own datum frame F_A: c.g. and full inertia tensor from swings (paper
eqs. 9-10; docs/aircraft-inertia.md). Pure: values in, values out; the rig file's [aircraft]
tables are read by station.io.aircraftfile, the command is station.cli.inertia.

    tensors.py     inertia tensors: components, parallel-axis terms, change of frame
    conversion.py  one swing: the aircraft's c.g. in F_A, the rig parts removed, eq. (9)'s rows
    combine.py     several swings: weighted least squares (eq. 10), sigma by the Jacobian, conditioning
    setup.py       the rig file's aircraft values; load conditions raw / corrected; added air
    swing.py       a FitResult as the conversion's input (values and labelled covariance)
    workflow.py    fit, convert, refit with the converted roll inertia
    scenario.py    the inverse: an aircraft of known mass properties hung at an attitude (simulations)
    table.py       the paper's Table 1 layout and the JSON of `station inertia --json`
"""

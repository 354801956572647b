"""The sweep runner (sweep.py: `python -m sweep`) and the equivalence check of two versions of a
script (equivalence.py: `python -m sweep.equivalence`). The run folders of each study live in
the folders beside them, sweep/<study>/."""

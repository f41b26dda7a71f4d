"""One-off experiments and the evidence behind past decisions (not part of the ffdem package).

Run them from the repository root as ``python -m experiments.<name> --help``;
experiments/README.md lists what each one asked, what it found and what it set.
"""

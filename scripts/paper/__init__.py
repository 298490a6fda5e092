"""Paper-reproduction code that no agent uses: the IV-D Lipschitz comparison
(:mod:`lipschitz`) and the paper's printed conditions with the prose of each correction
(:mod:`readings`). ``scripts/reproduce_paper.py`` imports them as ``paper.*`` (``scripts/``
is first on ``sys.path`` when a script runs)."""

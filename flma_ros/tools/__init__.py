"""
Tools on top of the core.

``analyze`` (bags), ``reproduce`` (the paper's claims), ``design`` (the six-step
algorithm's command line) and ``model_demo``.
"""

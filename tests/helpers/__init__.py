"""The tests' shared helpers (``from helpers import fake_data``; pytest puts ``tests/`` on ``sys.path``):
``fake_data`` (tiny hand-made routes), ``model_params`` (the registry's models as parameters),
``session_tmp`` (the folder and lock the xdist workers share) and ``sweep_kill`` (a callback that ends a
sweep mid-training)."""

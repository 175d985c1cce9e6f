"""The shared transform test base (``transform_base.py``) and the third-party env (``pointenv.py``) of these tests."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))   # --import-mode=importlib: make the helpers importable


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: a test that takes more than a few seconds (subprocesses, ParallelEnv)")

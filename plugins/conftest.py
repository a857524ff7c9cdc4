"""The plugins' own tests (``plugins/<name>/tests/``) share the fixtures and the Hypothesis profiles of
tests/conftest.py (one definition: importing it registers and loads the profiles)."""
from tests.conftest import tmp_cache  # noqa: F401

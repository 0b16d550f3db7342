"""Suite-wide test settings.

Tests write only under temporary folders, never into the working tree: hypothesis keeps no example
database (``database=None``) and its home folder (where it caches constants) is a temporary folder
removed at exit; pytest's cache plugin is off (``-p no:cacheprovider`` in pyproject.toml).
"""

import atexit
import shutil
import tempfile

from hypothesis import settings
from hypothesis.configuration import set_hypothesis_home_dir

_home = tempfile.mkdtemp(prefix="rink_sim-hypothesis-")
atexit.register(shutil.rmtree, _home, ignore_errors=True)
set_hypothesis_home_dir(_home)
settings.register_profile("rink_sim", database=None, deadline=None)
settings.load_profile("rink_sim")

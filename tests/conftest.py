"""Test-session settings:

* Records (``common.records``) are true frozen dataclasses in the suite: an assignment to one on
  any path the tests run raises.  Set before pytest imports a test module, so before the project
  loads; the suite's subprocesses inherit it.
* Runs started by the tests write their field logs to a temporary folder, not to the checkout's
  logs/ (``hil.record.field_log.default_log_path`` reads ``HIL_LOGS_DIR``).
* The default core socket (``hil.core.protocol``, under ``XDG_RUNTIME_DIR``) is the session's own,
  so the suite never meets a core the user is running, nor another session's (``-n 2``).
* So is ``XDG_STATE_HOME``, where the boat's cores keep the encoders' zero
  (``drivers.encoder_zero``): a test's ``hil run`` never reads or writes the user's.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile
from collections.abc import Iterator

import pytest

_RUNTIME_DIR = tempfile.mkdtemp(prefix="hil-test-runtime-")
os.environ["XDG_RUNTIME_DIR"] = _RUNTIME_DIR
atexit.register(shutil.rmtree, _RUNTIME_DIR, ignore_errors=True)
_STATE_DIR = tempfile.mkdtemp(prefix="hil-test-state-")
os.environ["XDG_STATE_HOME"] = _STATE_DIR
atexit.register(shutil.rmtree, _STATE_DIR, ignore_errors=True)


@pytest.fixture(autouse=True, scope="session")
def _field_logs_in_a_temporary_folder(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    old = os.environ.get("HIL_LOGS_DIR")
    os.environ["HIL_LOGS_DIR"] = str(tmp_path_factory.mktemp("field-logs"))
    yield
    if old is None:
        os.environ.pop("HIL_LOGS_DIR", None)
    else:
        os.environ["HIL_LOGS_DIR"] = old

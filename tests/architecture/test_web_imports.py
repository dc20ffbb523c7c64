"""The web process never loads torch: what it imports (URLs, views, admin, services) keeps torch out.

Nor the simulator, the renderer's encoders or Gymnasium (about 100 MB of a process between them):
a web process that serves annotators and PMs loads them only when a request needs them (an
upload's sizes, an MJCF check).
"""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: Run in a fresh interpreter: records the project files on the stack when torch is first imported.
PROBE = textwrap.dedent(
    """
    import sys, traceback

    class TorchSpy:
        def find_spec(self, name, path=None, target=None):
            if name == "torch" and "torch" not in sys.modules:
                chain = [f"{f.filename}:{f.lineno}" for f in traceback.extract_stack()
                         if f.filename.startswith(sys.argv[1]) and "/.venv/" not in f.filename]
                print("torch imported from: " + " <- ".join(reversed(chain)))
            return None

    sys.meta_path.insert(0, TorchSpy())
    import django

    django.setup()
    for module in sys.argv[2:]:
        __import__(module)
    print("torch loaded" if "torch" in sys.modules else "torch not loaded")
    print("heavy:", sorted(m for m in ("mujoco", "gymnasium", "cv2", "av", "OpenGL") if m in sys.modules))
    """
)


def _import_in_fresh_process(*modules: str) -> str:
    env = {**os.environ, "DJANGO_SETTINGS_MODULE": "config.settings.test"}
    done = subprocess.run(
        [sys.executable, "-c", PROBE, str(ROOT), *modules],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300, check=True,
    )  # fmt: skip
    return done.stdout


def test_loading_the_url_configuration_does_not_import_torch():
    out = _import_in_fresh_process("config.urls")
    assert "torch not loaded" in out, out


def test_a_worker_that_imports_the_reward_model_tasks_does_not_import_torch_until_it_trains():
    out = _import_in_fresh_process("reward_models.tasks")
    assert "torch not loaded" in out, out


def test_loading_the_url_configuration_does_not_import_the_simulator_or_the_encoders():
    out = _import_in_fresh_process("config.urls", "annotation.datasets.exports")
    assert "heavy: []" in out, out

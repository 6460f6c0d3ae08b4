"""The controllers never import mujoco: they cannot know which plant runs."""

import subprocess
import sys


def test_controllers_do_not_import_mujoco():
    code = (
        "import sys\n"
        "import formation_mj.control.ttc, formation_mj.control.fuzzy, "
        "formation_mj.control.combined, formation_mj.control.neighbours, "
        "formation_mj.control.switching, formation_mj.control.step, formation_mj.references, "
        "formation_mj.planner\n"
        "print('mujoco' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"

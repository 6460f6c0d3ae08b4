"""The controllers never import mujoco: they cannot know which plant runs."""

import subprocess
import sys


def test_controllers_do_not_import_mujoco():
    code = (
        "import sys\n"
        "import formation_mj.control.cosic2013.ttc, formation_mj.control.cosic2013.fuzzy, "
        "formation_mj.control.cosic2013.combined, formation_mj.control.neighbours, "
        "formation_mj.control.switching, formation_mj.control.cosic2013.step, "
        "formation_mj.control.references, "
        "formation_mj.control.planner\n"
        "print('mujoco' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"

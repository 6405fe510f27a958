"""LeRobot finds the plugin by distribution-name prefix, in a fresh interpreter, with no flags."""

import json
import subprocess
import sys

PROBE = """
import json, sys
from lerobot.utils.import_utils import register_third_party_plugins
register_third_party_plugins()
from lerobot.configs.policies import PreTrainedConfig
from lerobot.envs.configs import EnvConfig
from lerobot.robots.config import RobotConfig
print(json.dumps({
    "imported": "lerobot_dexskills" in sys.modules,
    "policies": sorted(PreTrainedConfig.get_known_choices()),
    "robots": sorted(RobotConfig.get_known_choices()),
    "envs": sorted(EnvConfig.get_known_choices()),
}))
"""


def test_register_third_party_plugins_imports_and_registers_everything():
    out = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, check=True, timeout=300)
    found = json.loads(out.stdout.strip().splitlines()[-1])
    assert found["imported"]
    assert "dexskills" in found["policies"]
    assert "ur5_allegro" in found["robots"]
    assert "dexskills_sim" in found["envs"]

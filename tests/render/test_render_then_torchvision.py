"""A process that rendered first can still load torchvision / timm (the demo synthesises, then trains)."""

import subprocess
import sys


def test_torchvision_loads_after_a_gl_context_exists():
    code = (
        "from cov2pose.render import create_context\n"
        "create_context().release()\n"
        "import timm, torchvision.ops\n"
        "print('loaded')\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "loaded" in proc.stdout

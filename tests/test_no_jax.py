"""``shadingrig.rigs`` is the layer a pipeline reads rigs with: it loads, saves and exports with no JAX.

Issue 12: a process in which ``import jax`` fails loads the example rig and its mesh, and writes it through
every exporter (Blender, USD, OSL, Maya).
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_SCRIPT = textwrap.dedent(
    """
    import sys
    for name in ("jax", "jaxlib", "optimistix", "equinox", "lineax", "mitsuba", "drjit"):
        sys.modules[name] = None   # any import of these now raises ImportError
    from pathlib import Path
    out = Path(sys.argv[2])
    from shadingrig.rigs import Rig, load_mesh
    from shadingrig.rigs.export import EXPORTERS, export_rig
    rig = Rig.load(sys.argv[1])
    mesh = load_mesh(rig.mesh_path)
    for name in sorted(EXPORTERS):
        written = export_rig(rig, name, out / name)
        assert written, name
        print(name, len(written), sorted(p.name for p in written)[0])
    print("loaded:", sorted(m for m in sys.modules if m.split(".")[0] in ("jax", "jaxlib", "mitsuba", "drjit")
                             and sys.modules[m] is not None))
    print("vertices", len(mesh.vertices))
    """
)


def test_rigs_and_every_exporter_work_where_jax_cannot_be_imported(tmp_path: Path) -> None:
    pytest.importorskip("pxr")
    out = subprocess.run(
        [sys.executable, "-c", _SCRIPT, str(ROOT / "examples" / "spot_rig.json"), str(tmp_path)],
        capture_output=True, text=True, timeout=300,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    lines = out.stdout.splitlines()
    assert [ln.split()[0] for ln in lines[:4]] == ["blender", "maya", "osl", "usd"]
    assert all(int(ln.split()[1]) >= 1 for ln in lines[:4])
    assert "loaded: []" in lines
    assert (tmp_path / "usd").is_dir() and any((tmp_path / "usd").iterdir())
    assert int(lines[-1].split()[1]) > 1000   # Spot has 2930 vertices

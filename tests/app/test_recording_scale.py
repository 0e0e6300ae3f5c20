"""In the Rerun recording the UUVs are drawn at a radius that reads at the fleet's scale
(issue 18, item 7): derived from the deployed fleet's extent, read back with rerun's own
reader (``rerun.chunk.RrdReader``)."""

from __future__ import annotations

import numpy as np
import rerun as rr

from uuvnet.app.recording import RerunRecorder
from uuvnet.app.recording.writer import fleet_view
from uuvnet.core.observe import RunSetup


def _fleet(scale: float) -> np.ndarray:
    """A 4 x 4 x 2 grid of UUVs 6 m apart, times ``scale``."""
    g = np.stack(np.meshgrid(np.arange(4), np.arange(4), np.arange(2)), -1).reshape(-1, 3)
    return (10.0 + 6.0 * g) * scale


def _record(path, positions: np.ndarray, **kw) -> None:
    n = len(positions)
    setup = RunSetup(
        scenario="grid", seed=0, n_uuvs=n, root=n - 1, dt_s=0.3,
        workspace_m=tuple(float(v) for v in positions.max(axis=0) + 10.0),
        sphere_centers=np.zeros((0, 3)), sphere_radii=np.zeros(0), meshes=[],
        moving_sphere_radii=np.zeros(0), initial_positions=positions,
    )  # fmt: skip
    rec = RerunRecorder(path, trail_s=0.0, **kw)
    rec.on_setup(setup)
    for k in range(1, 4):
        rec.on_tick(0.3 * k, positions, np.zeros(n, dtype=int), np.zeros((0, 3)))
    rec.on_finish(None)


def _radii(path) -> np.ndarray:
    """Every UUV point radius in the file, by rerun's reader."""
    out = []
    for chunk in rr.chunk.RrdReader(str(path)).stream().to_chunks():
        if chunk.entity_path.strip("/") == "world/uuvs":
            batch = chunk.to_record_batch()
            if "Points3D:radii" in batch.schema.names:
                for row in batch.column("Points3D:radii").to_pylist():
                    out.extend(row or [])
    return np.asarray(out, dtype=float)


def _reads_at_scale(radii: np.ndarray, positions: np.ndarray) -> bool:
    """Non-root points between 1 % and 2 % of the framed box's largest side."""
    side = float(fleet_view(positions)[1].max())
    small = radii[radii <= radii.min() * 1.01]
    return len(small) > 0 and bool(((small >= 0.01 * side) & (small <= 0.02 * side)).all())


def test_uuv_radius_follows_the_fleet_extent(tmp_path):
    got = {}
    for scale in (1.0, 10.0):
        pos = _fleet(scale)
        path = tmp_path / f"s{scale:g}.rrd"
        _record(path, pos)
        radii = _radii(path)
        assert len(radii) == 4 * len(pos)  # the deployed fleet (t = 0) and three ticks
        assert _reads_at_scale(radii, pos), (scale, radii.min())
        got[scale] = radii.min() / float(fleet_view(pos)[1].max())
    np.testing.assert_allclose(got[10.0], got[1.0], rtol=1e-5)  # one fraction of the view
    # the root is drawn 1.4x bigger
    r = _radii(tmp_path / "s1.rrd")
    np.testing.assert_allclose(r.max(), 1.4 * r.min(), rtol=1e-5)


def test_negative_control_a_fixed_radius_does_not_read_at_every_scale(tmp_path):
    """The old fixed 0.6 m reads for one fleet size at most; an explicit radius is kept."""
    verdicts = []
    for scale in (1.0, 10.0):
        pos = _fleet(scale)
        path = tmp_path / f"fixed{scale:g}.rrd"
        _record(path, pos, uuv_radius_m=0.6)
        radii = _radii(path)
        np.testing.assert_allclose(radii.min(), 0.6, rtol=1e-6)
        verdicts.append(_reads_at_scale(radii, pos))
    assert not all(verdicts)


def test_radius_keeps_neighbours_apart(tmp_path):
    """A dense fleet: the radius is capped by the spacing, the points do not merge."""
    pos = _fleet(1.0)
    pos = np.concatenate([pos, pos + [0.5, 0.0, 0.0]])  # pairs 0.5 m apart
    path = tmp_path / "dense.rrd"
    _record(path, pos)
    assert 2 * _radii(path).min() < 0.5

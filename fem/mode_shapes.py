"""Mode shapes to a VTU file ParaView opens: the blade as hexahedra, the levers as lines.

One point field per mode (``mode_01_23.1Hz``), the displacement (m, mass-normalised shapes);
in ParaView apply "Warp By Vector" on a field to see the shape.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from chatter.atomic import atomic_write


def write_mode_shapes(model, modes, path: str | Path, *, n_modes: int = 10) -> Path:
    import meshio

    blade = model.blade
    A = model.assembly
    smesh = blade.smesh
    nd = blade.ops.basis.nodal_dofs  # (3, n_vertices)
    xs_all = blade.line.basis.doflocs[0]
    order = np.argsort(xs_all)
    xs = xs_all[order]
    nv = smesh.mesh.p.shape[1]
    nx = len(xs)
    yz = smesh.mesh.p
    pts_blade = np.column_stack([np.repeat(xs, nv), np.tile(yz[0], nx), np.tile(yz[1], nx)])
    t = smesh.mesh.t  # (4, n_quads)
    hexes = []
    for j in range(nx - 1):
        a, b = j * nv, (j + 1) * nv
        hexes.append(np.column_stack([t[0] + a, t[1] + a, t[2] + a, t[3] + a,
                                      t[0] + b, t[1] + b, t[2] + b, t[3] + b]))
    hexes = np.vstack(hexes)
    # frame: nodes and beams (positions relative to the vertebra axis; lift to blade frame)
    from fem.section_basis import vertebra_center

    zc = vertebra_center(smesh, blade.ops)[1]
    frame = model.tree.frame
    fpts = np.asarray(frame.nodes_m) + np.array([0.0, 0.0, zc])
    lines = np.array([[b.node_i, b.node_j] for b in frame.beams]) + len(pts_blade)
    points = np.vstack([pts_blade, fpts])
    T = frame.constraint_matrix()
    data = {}
    r = blade.basis.r
    Phi = blade.basis.Phi
    sec_dofs = nd.T  # (nv, 3)
    for k in range(min(n_modes, len(modes.frequency_hz))):
        v = modes.shapes[:, k]
        q = v[A.slices["blade"]].reshape(-1, r)[order]  # (nx, r)
        u_sec = q @ Phi[sec_dofs.ravel()].T  # (nx, nv*3)
        ub = u_sec.reshape(nx * nv, 3)
        uf_full = T @ v[A.slices["frame"]]
        uf = uf_full.reshape(-1, 6)[:, :3]
        data[f"mode_{k + 1:02d}_{modes.frequency_hz[k]:.1f}Hz"] = np.vstack([ub, uf])
    mesh = meshio.Mesh(points, [("hexahedron", hexes), ("line", lines)], point_data=data)

    def write(tmp: str) -> None:
        meshio.write(tmp, mesh, file_format="vtu")

    return atomic_write(path, write)


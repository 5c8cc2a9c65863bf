"""Looking at a mesh: ``info``, ``salient``, ``regions``."""

from __future__ import annotations

from meshmark.cli.common import _check_output, _print_json
from meshmark.errors import MeshmarkError


def _cmd_info(args) -> int:
    from meshmark.mesh import TINY_PART, check_mesh, load_mesh, surface_diagonal
    from meshmark.seams import weld

    mesh = load_mesh(args.mesh)
    info = {"path": str(args.mesh), "format": mesh.format,
            "n_file_faces": len(mesh._polygon_arrays()[0])}
    info.update(check_mesh(mesh.vertices, mesh.faces).to_dict())
    welded = weld(mesh.vertices, mesh.faces)
    surface = check_mesh(welded.vertices, welded.faces) if not welded.identity else None
    info["n_coincident_vertices"] = welded.n_merged
    info["watermark_surface"] = {
        "n_vertices": int(welded.vertices.shape[0]),
        "n_components": surface.n_components if surface else info["n_components"],
        "n_boundary_loops": surface.n_boundary_loops if surface else info["n_boundary_loops"],
        "n_nonmanifold_edges": (surface.n_nonmanifold_edges if surface
                                else info["n_nonmanifold_edges"]),
        "n_duplicate_faces_dropped": welded.n_duplicate_faces,
        "diagonal": surface_diagonal(welded.vertices, welded.faces),
    }
    if args.json:
        _print_json(info)
        return 0
    g = "n/a (non-manifold or non-orientable)" if info["genus"] is None else info["genus"]
    attrs = ", ".join(f"{k} {tuple(v.shape[1:]) or ''}".strip()
                      for k, v in mesh.vertex_attributes.items()) or "none"
    print(f"{info['path']} ({info['format']})\n"
          f"  vertices            {info['n_vertices']}\n"
          f"  faces               {info['n_faces']} triangles"
          f" ({info['n_file_faces']} faces in the file)\n"
          f"  edges               {info['n_edges']}\n"
          f"  components          {info['n_components']}\n"
          f"  boundary loops      {info['n_boundary_loops']} ({info['n_boundary_edges']} edges)\n"
          f"  non-manifold        {info['n_nonmanifold_edges']} edges, "
          f"{info['n_nonmanifold_vertices']} vertices\n"
          f"  unreferenced verts  {info['n_unreferenced_vertices']}\n"
          f"  degenerate faces    {info['n_degenerate_faces']}\n"
          f"  Euler char., genus  {info['euler_characteristic']}, {g}\n"
          f"  closed / oriented   {info['is_closed']} / {info['is_oriented']}\n"
          f"  bbox diagonal       {info['bbox_diagonal']:.6g}\n"
          f"  vertex attributes   {attrs}")
    ws = info["watermark_surface"]
    print("  for the watermark:\n"
          f"    coincident vertices welded (seams): {info['n_coincident_vertices']} -> "
          f"{ws['n_vertices']} vertices, {ws['n_components']} components, "
          f"{ws['n_boundary_loops']} boundary loops; copies move identically\n"
          f"    repeated faces dropped: {ws['n_duplicate_faces_dropped']} (their area would count "
          f"twice)\n"
          f"    unreferenced vertices are not moved; degenerate faces carry no area\n"
          f"    non-manifold edges ({ws['n_nonmanifold_edges']}): the cotan Laplacian sums every "
          f"face on an edge (well-posed); carriers are balls of surface, not charts\n"
          f"    components: the global carrier spans them all, local carriers are balls of "
          f"surface (any component); parts under {100 * TINY_PART:g} % of the area do not "
          f"count for the size (diagonal {ws['diagonal']:.6g})")
    return 0


def _cmd_salient(args) -> int:
    from meshmark.mesh import load_mesh
    from meshmark.saliency import salient_points

    mesh = load_mesh(args.mesh)
    kw = {"n_points": args.n_points}
    if args.t is not None:
        kw["t"] = args.t
    if args.k is not None:
        kw["k"] = args.k
    sp = salient_points(mesh.vertices, mesh.faces, **kw)
    if args.json:
        _print_json({"path": str(args.mesh), **sp.to_dict()})
        return 0
    print(f"{args.mesh}: {len(sp.indices)} salient points (t = {sp.t:g} / lambda2, "
          f"lambda2 = {sp.lambda2:.6g})")
    for i, p, a, q in zip(sp.indices, sp.positions, sp.adf, sp.persistence, strict=True):
        print(f"  vertex {i:7d}  ({p[0]:.6g}, {p[1]:.6g}, {p[2]:.6g})  adf {a:.6g}  "
              f"persistence {q:.3f}")
    return 0


def _region_colours(label):
    """Distinct RGB (uint8) per region id: golden-ratio hues; unreachable (-1) grey."""
    import colorsys

    import numpy as np

    p = int(label.max(initial=-1)) + 1
    pal = np.array([colorsys.hsv_to_rgb((0.61803398875 * r) % 1.0, 0.75, 0.95) for r in range(p)]
                   + [(0.5, 0.5, 0.5)]).reshape(-1, 3)
    return np.round(pal[np.where(label >= 0, label, p)] * 255).astype(np.uint8)


def _cmd_regions(args) -> int:
    import numpy as np

    from meshmark.mesh import load_mesh, mesh_from_arrays, save_mesh
    from meshmark.regions import voronoi_regions
    from meshmark.saliency import salient_points

    if args.out:
        _check_output(args.out, args.mesh)
    mesh = load_mesh(args.mesh)
    V, F = mesh.vertices, mesh.faces
    sp = salient_points(V, F)
    if len(sp.indices) == 0:
        raise MeshmarkError(f"no salient points found on {args.mesh}")
    reg = voronoi_regions(V, F, sp.indices)
    if args.out:
        save_mesh(mesh_from_arrays(V, F, vertex_attributes={"color": _region_colours(reg.label)}),
                  args.out)
    rows = []
    for r in range(reg.n_regions):
        d = reg.distance[reg.vertices[r]]
        rows.append({"region": r, "seed": int(reg.seeds[r]), "n_vertices": int(len(reg.vertices[r])),
                     "n_faces": int(len(reg.faces[r])),
                     "max_distance": float(d.max()) if d.size else 0.0,
                     "neighbours": [int(x) for x in reg.neighbours[r]]})
    n_unreached = int(np.sum(reg.label < 0))
    if args.json:
        _print_json({"path": str(args.mesh), "n_vertices": int(len(V)), "n_faces": int(len(F)),
                     "n_regions": reg.n_regions, "n_unreached_vertices": n_unreached,
                     "regions": rows, "out": str(args.out) if args.out else None})
        return 0
    print(f"{args.mesh}: {reg.n_regions} geodesic Voronoi regions around the salient points"
          + (f", {n_unreached} vertices unreached" if n_unreached else ""))
    for row in rows:
        print(f"  region {row['region']:2d}  seed {row['seed']:7d}  {row['n_vertices']:7d} vertices"
              f"  {row['n_faces']:7d} faces  radius {row['max_distance']:.6g}"
              f"  neighbours {row['neighbours']}")
    if args.out:
        print(f"wrote {args.out} (per-vertex region colours)")
    return 0

"""pickfirst perception: pure functions from RGB-D images to heightmaps, suction points
and object identities (see docs/perception.md).

Modules: `types` (the vocabulary), `errors`, `geometry` (checks, back-projection,
transforms, ARC file I/O), `floor` (per-camera floor levelling), `heightmap`
(background subtraction, multi-view fusion), `normals`, `suction` (normal-variance
affordance, proposals), `recognition` (cross-domain descriptor, weight-aided decision),
`held` (held-object segmentation by depth), `preview` and `benchmark` (scripts on
the ARC sample data). Nothing here imports another pickfirst package.
"""

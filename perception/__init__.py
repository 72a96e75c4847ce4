"""pickfirst perception: pure functions from RGB-D images to heightmaps, suction and
grasp proposals, and object identities (see docs/perception.md).

Modules: `types` (the vocabulary), `errors`, `geometry` (checks, back-projection,
transforms, ARC file I/O), `floor` (per-camera floor levelling), `heightmap`
(background subtraction, multi-view fusion, missing-depth fill), `normals`, `suction`
(normal-variance affordance on camera views and on heightmaps, proposals), `grasp`
(parallel-jaw and flush grasp baseline on heightmaps), `metrics` (precision against
labels, the paper's Table 2), `recognition` (cross-domain descriptor, weight-aided
decision), `held` (held-object segmentation by depth), `reference` (plain
implementations the benchmarks and tests compare against), `preview` and `benchmark`
(scripts on the ARC sample data). Nothing here imports another pickfirst package.
"""

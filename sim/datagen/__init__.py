"""Labelled affordance data sets from the pybullet cell (docs/datagen.md).

Cluttered one-bin scenes, their overhead RGB-D views and empty-bin backgrounds, and
labels got by physically trying each primitive in the sim: suction at pixels of the
views, parallel-jaw grasps at cells of the heightmap grid. Train scenes hold only
known objects, test scenes only novel ones (`sim.objects.pool_indices`).

Modules, one job each: `config` (settings, scene seeds, the cell and the heightmap
grid), `scene` (build a scene, render it, ground truth along rays), `suction_trials`,
`grasp_trials`, `writer` (the files), `run` (scenes over worker processes).

The fused heightmaps (`heightmap-color/`, `heightmap-depth/`) are not made here: `sim`
does not import `perception`; `pickfirst sim datagen` fuses them from the saved views
as each scene is written.
"""
from sim.datagen.config import DatagenConfig, SceneJob, scene_jobs, scene_seed
from sim.datagen.run import SceneSummary, generate, generate_scene

__all__ = ["DatagenConfig", "SceneJob", "SceneSummary", "generate", "generate_scene", "scene_jobs", "scene_seed"]

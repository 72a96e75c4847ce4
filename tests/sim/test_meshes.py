"""Textured meshes: OBJ reading, decimation that keeps the outline, one texture atlas."""
import cv2
import numpy as np
import pytest

from sim.meshes import (MeshError, TexturedMesh, bake_atlas, box_mesh, cylinder_mesh, decimate, face_normals, outward,
                        read_obj, write_obj)


def _write_two_material_obj(folder, grid: int = 30):
    """A flat (grid x grid) sheet, 10 cm square: the left half material_0 (red picture),
    the right half material_1 (blue picture), plus one quad with no texture coordinates."""
    red = np.zeros((40, 40, 3), np.uint8)
    red[..., 2] = 255  # BGR
    blue = np.zeros((40, 40, 3), np.uint8)
    blue[..., 0] = 255
    (folder / "textures").mkdir()
    cv2.imwrite(str(folder / "textures" / "0.jpg"), red)
    cv2.imwrite(str(folder / "textures" / "1.jpg"), blue)
    (folder / "mesh.mtl").write_text("newmtl material_0\nmap_Kd textures/0.jpg\nnewmtl material_1\nmap_Kd textures/1.jpg\n")
    lines = ["mtllib ./mesh.mtl"]
    xs = np.linspace(0, 0.1, grid + 1)
    for y in xs:
        for x in xs:
            lines.append(f"v {x} {y} 0")
            lines.append(f"vt {x / 0.1} {y / 0.1}")
    n = grid + 1
    for half in (0, 1):
        lines.append(f"usemtl material_{half}")
        for r in range(grid):
            for c in range(half * grid // 2, (half + 1) * grid // 2):
                a, b, d, e = r * n + c + 1, r * n + c + 2, (r + 1) * n + c + 2, (r + 1) * n + c + 1
                lines.append(f"f {a}/{a} {b}/{b} {d}/{d} {e}/{e}")  # a quad: fanned into two triangles
    path = folder / "mesh.obj"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_read_obj_fans_quads_and_finds_textures(tmp_path):
    mesh = read_obj(str(_write_two_material_obj(tmp_path)))
    assert len(mesh.faces) == 2 * 30 * 30
    assert mesh.materials == ["material_0", "material_1"]
    assert mesh.textures["material_1"].endswith("textures/1.jpg")
    np.testing.assert_allclose(mesh.extent, [0.1, 0.1, 0.0], atol=1e-9)
    assert set(np.unique(mesh.face_material)) == {0, 1}


@pytest.mark.parametrize("text, what", [
    ("v 0 0 0\nv 1 0 0\nf 1 2 3\n", "refers to vertex"),
    ("v 0 0 0\n", "no vertices or no faces"),
    ("v 0 zero 0\nf 1 1 1\n", "malformed line"),
    ("v nan 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n", "not finite"),
])
def test_bad_obj_is_named(tmp_path, text, what):
    path = tmp_path / "bad.obj"
    path.write_text(text)
    with pytest.raises(MeshError, match=what) as info:
        read_obj(str(path))
    assert str(path) in str(info.value)


def test_decimate_keeps_the_outline_and_respects_the_budget(tmp_path):
    mesh = read_obj(str(_write_two_material_obj(tmp_path)))
    small = decimate(mesh, 300)
    assert 0 < len(small.faces) <= 300
    np.testing.assert_allclose(small.extent, mesh.extent, atol=0.01)
    # every face keeps its own material: the left half stays material_0
    centres = small.vertices[small.faces].mean(axis=1)
    assert (small.face_material[centres[:, 0] < 0.045] == 0).all()
    assert (small.face_material[centres[:, 0] > 0.055] == 1).all()


def test_atlas_puts_each_material_in_its_tile_and_unseen_faces_in_the_fallback(tmp_path):
    mesh = read_obj(str(_write_two_material_obj(tmp_path)))
    mesh.uvs[mesh.face_uvs[0]] = -1.0  # the first face was seen by no camera
    baked, atlas = bake_atlas(mesh, tile=(40, 40), fallback_rgb=(0, 200, 0))
    assert baked.materials == ["atlas"]
    h, w = atlas.shape[:2]

    def colour_at(face: int) -> np.ndarray:
        u, v = baked.uvs[baked.face_uvs[face]].mean(axis=0)
        return atlas[int((1 - v) * (h - 1)), int(u * (w - 1))]

    left = int(np.flatnonzero(mesh.face_material == 0)[5])
    right = int(np.flatnonzero(mesh.face_material == 1)[5])
    assert colour_at(left)[0] > 200 and colour_at(left)[2] < 60  # red (RGB)
    assert colour_at(right)[2] > 200 and colour_at(right)[0] < 60  # blue
    np.testing.assert_array_equal(colour_at(0), [0, 200, 0])


def test_written_obj_reads_back_with_normals_that_face_out(tmp_path):
    box = box_mesh((0.1, 0.2, 0.3))
    path = tmp_path / "box.obj"
    write_obj(box, str(path), "texture.png")
    back = read_obj(str(path))
    np.testing.assert_allclose(back.extent, [0.1, 0.2, 0.3], atol=1e-6)
    assert (tmp_path / "box.mtl").read_text().count("map_Kd texture.png") == 1
    for mesh in (box, cylinder_mesh(0.05, 0.05, 0.2)):
        centres = mesh.vertices[mesh.faces].mean(axis=1)
        assert (np.einsum("ij,ij->i", face_normals(mesh), centres) > 0).all()  # outward on a convex solid


def test_outward_turns_faces_wound_inwards_wholly_or_in_patches():
    """pybullet's renderer culls faces seen from behind: a scan wound inwards showed the
    inside of its far side. The faces come out wound outwards, whichever were not."""
    cyl = cylinder_mesh(0.05, 0.05, 0.2)
    inside_out = TexturedMesh(cyl.vertices, cyl.uvs, cyl.faces[:, ::-1].copy(), cyl.face_uvs[:, ::-1].copy(),
                              cyl.face_material, cyl.materials)
    patchy = cyl.faces.copy()
    patchy[::3] = patchy[::3, ::-1]  # every third face turned
    mixed = TexturedMesh(cyl.vertices, cyl.uvs, patchy, cyl.face_uvs, cyl.face_material, cyl.materials)
    for mesh in (cyl, inside_out, mixed):
        fixed = outward(mesh)
        centres = fixed.vertices[fixed.faces].mean(axis=1)
        assert (np.einsum("ij,ij->i", face_normals(fixed), centres) > 0).all()
        assert sorted(map(sorted, fixed.faces.tolist())) == sorted(map(sorted, mesh.faces.tolist()))

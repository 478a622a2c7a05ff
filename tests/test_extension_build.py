"""The extension zip users download: built, installed into bpy as an extension, used.

The build runs ``tools/build_extension.py`` once per session (wheels cached in ``wheels/``);
installing and unwrapping happen in a subprocess whose Blender user directories point at a
temporary folder, so the developer's own Blender configuration is never touched.

The build downloads the manifest's wheels on first use, so the tests that need it carry the
``network`` marker and are skipped, with the reason, when a wheel is not cached and pip cannot
reach its package index (or ``CU_OFFLINE=1`` says there is no network). Under CI (``CI`` set)
they always run: a missing network there is a failure, not a skip.
"""

import importlib.util
import json
import os
import re
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

pytestmark = pytest.mark.blender

ROOT = Path(__file__).resolve().parents[1]


def _load_build_tool():
    # tools/ is not a package (it is excluded from the zip), so load the script by path.
    spec = importlib.util.spec_from_file_location("build_extension",
                                                  ROOT / "tools" / "build_extension.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


build_tool = _load_build_tool()

PLATFORMS = ["linux-x64", "windows-x64", "macos-arm64", "macos-x64"]
# A complete, valid list: one wheel per (dependency, platform, Python).
_PLATFORM_TAGS = {
    "linux-x64": "manylinux_2_17_x86_64.manylinux2014_x86_64",
    "windows-x64": "win_amd64",
    "macos-arm64": "macosx_12_0_arm64",
    "macos-x64": "macosx_10_13_x86_64",
}
COMPLETE = [f"./wheels/{dist}-1.0-cp{py}-cp{py}-{tag}.whl"
            for dist in ("scipy", "xatlas") for py in ("311", "313")
            for tag in _PLATFORM_TAGS.values()]


# --------------------------------------------------------------------------- pure checks


def test_complete_fabricated_list_passes():
    assert build_tool.check_wheel_coverage(COMPLETE, PLATFORMS) == []


def test_committed_manifest_wheels_cover_every_platform_and_python():
    with (ROOT / "blender_manifest.toml").open("rb") as fh:
        manifest = tomllib.load(fh)
    assert manifest["platforms"] == PLATFORMS
    assert len(manifest["wheels"]) == 3 * 4 * 2      # scipy, xatlas and (optional) cvxopt
    assert build_tool.check_wheel_coverage(manifest["wheels"], manifest["platforms"]) == []


def test_missing_platform_wheel_fails_the_check():
    wheels = [w for w in COMPLETE if not (w.startswith("./wheels/scipy-") and "cp313" in w
                                          and "macosx_10_13_x86_64" in w)]
    assert len(wheels) == len(COMPLETE) - 1
    errors = build_tool.check_wheel_coverage(wheels, PLATFORMS)
    assert errors == ["no scipy wheel for macos-x64 on Python 3.13"]


def test_platform_without_any_wheel_fails_for_each_dependency_and_python():
    wheels = [w for w in COMPLETE if "win_amd64" not in w]
    errors = build_tool.check_wheel_coverage(wheels, PLATFORMS)
    assert sorted(errors) == sorted(f"no {d} wheel for windows-x64 on Python {p}"
                                    for d in ("scipy", "xatlas") for p in ("3.11", "3.13"))


def test_optional_dependency_may_lack_a_platform_but_not_have_two():
    cvx = [f"./wheels/cvxopt-1.0-cp{py}-cp{py}-{tag}.whl" for py in ("311", "313")
           for tag in _PLATFORM_TAGS.values() if tag != "win_amd64"]
    assert build_tool.check_wheel_coverage(COMPLETE + cvx, PLATFORMS) == []
    doubled = cvx + [cvx[0].replace("-1.0-", "-1.1-")]
    assert build_tool.check_wheel_coverage(COMPLETE + doubled, PLATFORMS) == [
        f"2 cvxopt wheels for linux-x64 on Python 3.11 (need exactly one): "
        f"{Path(cvx[0]).name}, {Path(doubled[-1]).name}"]
    # a required dependency stays required next to an optional one
    no_xatlas = [w for w in COMPLETE if not ("xatlas" in w and "win_amd64" in w)]
    assert sorted(build_tool.check_wheel_coverage(no_xatlas + cvx, PLATFORMS)) == [
        "no xatlas wheel for windows-x64 on Python 3.11",
        "no xatlas wheel for windows-x64 on Python 3.13"]


def test_numpy_wheel_fails_the_check():
    wheels = COMPLETE + [f"./wheels/numpy-1.26.4-cp311-cp311-{_PLATFORM_TAGS['linux-x64']}.whl"]
    errors = build_tool.check_wheel_coverage(wheels, PLATFORMS)
    assert len(errors) == 1 and "numpy must not be bundled" in errors[0]


def test_two_wheels_for_one_slot_and_unlisted_platform_fail_the_check():
    wheels = COMPLETE + ["./wheels/xatlas-1.0-cp311-cp311-macosx_10_9_universal2.whl",
                         "./wheels/scipy-1.0-cp311-cp311-manylinux2014_aarch64.whl"]
    errors = build_tool.check_wheel_coverage(wheels, PLATFORMS)
    assert any("2 xatlas wheels for macos-x64 on Python 3.11" in e for e in errors)
    assert any("2 xatlas wheels for macos-arm64 on Python 3.11" in e for e in errors)
    assert any("linux-arm64, which the manifest's platforms do not list" in e for e in errors)
    assert len(errors) == 3


def test_listed_wheel_missing_on_disk_fails_the_check(tmp_path):
    (tmp_path / "wheels").mkdir()
    with zipfile.ZipFile(tmp_path / "wheels" / "scipy-1.0-cp311-cp311-win_amd64.whl", "w") as zf:
        zf.writestr("scipy/__init__.py", b"")
    (tmp_path / "wheels" / "xatlas-1.0-cp311-cp311-win_amd64.whl").write_bytes(b"not a zip")
    listed = ["./wheels/scipy-1.0-cp311-cp311-win_amd64.whl",
              "./wheels/xatlas-1.0-cp311-cp311-win_amd64.whl",
              "./wheels/xatlas-1.0-cp313-cp313-win_amd64.whl"]
    assert build_tool.check_wheel_files(tmp_path, listed) == [
        "listed wheel is not a valid zip file: ./wheels/xatlas-1.0-cp311-cp311-win_amd64.whl",
        "listed wheel missing on disk: ./wheels/xatlas-1.0-cp313-cp313-win_amd64.whl",
    ]


def test_zip_check_rejects_dev_files_and_missing_modules(tmp_path):
    zip_path = tmp_path / "x.zip"
    with zipfile.ZipFile(zip_path, "w") as zf:
        for name in ("blender_manifest.toml", "__init__.py", "tests/test_a.py", "Makefile",
                     "wheels/scipy-1.0-cp311-cp311-win_amd64.whl"):
            zf.writestr(name, b"")
    errors = build_tool.check_zip(zip_path, ["__init__.py", "solvers/lscm.py"],
                                  ["./wheels/scipy-1.0-cp311-cp311-win_amd64.whl",
                                   "./wheels/xatlas-1.0-cp311-cp311-win_amd64.whl"])
    assert sorted(errors) == sorted([
        "x.zip: package module missing: solvers/lscm.py",
        "x.zip: development file in zip: tests/test_a.py",
        "x.zip: development file in zip: Makefile",
        "x.zip: wheel missing from zip: wheels/xatlas-1.0-cp311-cp311-win_amd64.whl",
    ])


# --------------------------------------------------------------------------- real build


def missing_wheels(root: Path) -> list[str]:
    """The manifest's wheels (``./wheels/x.whl``) not yet downloaded into ``root/wheels``."""
    return [w for w in build_tool.read_manifest(root)["wheels"] if not (root / w).is_file()]


def _truthy(name: str) -> bool:
    return os.environ.get(name, "").strip().lower() not in ("", "0", "false", "no")


def offline_reason(missing: list[str], probe_timeout: float = 5.0) -> str | None:
    """Why the build cannot fetch ``missing`` here (a skip reason), or None when it can try.

    None when nothing is missing or under CI; otherwise ``CU_OFFLINE=1``, or pip failing to
    reach its package index with one quick query (``pip index versions`` of a missing wheel's
    distribution, no retries: the very index and settings the build's ``pip download`` uses).
    """
    if not missing or _truthy("CI"):
        return None
    what = (f"{len(missing)} of the manifest's wheels are not in wheels/ "
            f"(first: {Path(missing[0]).name})")
    fix = "run `make build` once with network to cache them"
    if os.environ.get("CU_OFFLINE", "").strip() == "1":
        return f"CU_OFFLINE=1 and {what}; {fix}"
    dist = build_tool.parse_wheel_filename(Path(missing[0]).name).distribution
    command = [sys.executable, "-m", "pip", "index", "versions", dist, "--retries", "0",
               "--timeout", str(probe_timeout), "--disable-pip-version-check"]
    try:
        probe = subprocess.run(command, capture_output=True, text=True,
                               timeout=10 * probe_timeout)
    except subprocess.TimeoutExpired:
        return f"{what}, and pip's package index did not answer in {10 * probe_timeout:g} s; {fix}"
    if probe.returncode != 0:
        last = (probe.stderr.strip() or probe.stdout.strip() or "no output").splitlines()[-1]
        # pip reports an unreachable index as "No matching distribution found" (it logs the
        # connection error only when it retries), so say both possibilities
        return (f"{what}, and pip cannot reach its package index or finds no {dist} there "
                f"(`pip index versions {dist}`: {last}); {fix}")
    return None


def test_offline_reason_names_the_cause(tmp_path, monkeypatch):
    (tmp_path / "blender_manifest.toml").write_bytes((ROOT / "blender_manifest.toml").read_bytes())
    missing = missing_wheels(tmp_path)
    assert len(missing) == 24
    for name in ("CI", "CU_OFFLINE", "PIP_INDEX_URL", "PIP_EXTRA_INDEX_URL", "PIP_FIND_LINKS",
                 "PIP_NO_INDEX", "PIP_CONFIG_FILE"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("CU_OFFLINE", "1")
    reason = offline_reason(missing)
    assert reason.startswith("CU_OFFLINE=1 and 24 of the manifest's wheels are not in wheels/")
    assert "make build" in reason
    # an index nobody serves (loopback, discard port: refused at once) is unreachable
    monkeypatch.delenv("CU_OFFLINE")
    monkeypatch.setenv("PIP_CONFIG_FILE", os.devnull)
    monkeypatch.setenv("PIP_INDEX_URL", "http://127.0.0.1:9/simple/")
    reason = offline_reason(missing, probe_timeout=2)
    assert reason is not None and "pip cannot reach its package index or finds no scipy" \
        in reason, reason
    assert "`pip index versions scipy`" in reason
    # under CI the tests must run, network or not; with every wheel cached nothing is needed
    monkeypatch.setenv("CI", "true")
    assert offline_reason(missing) is None
    monkeypatch.delenv("CI")
    assert offline_reason([]) is None


@pytest.fixture(scope="session")
def built_zips(tmp_path_factory):
    reason = offline_reason(missing_wheels(ROOT))
    if reason is not None:
        pytest.skip(f"extension build needs the network: {reason}")
    out = tmp_path_factory.mktemp("dist")
    result = subprocess.run([sys.executable, str(ROOT / "tools" / "build_extension.py"),
                             "--output-dir", str(out)],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout + result.stderr
    zips = {p.name: p for p in out.glob("*.zip")}
    yield zips
    for path in zips.values():
        path.unlink()   # ~300 MB in total; do not leave them in the pytest temp dirs


@pytest.mark.network
def test_build_makes_one_validated_zip_per_platform(built_zips):
    assert sorted(built_zips) == sorted(f"constrained_unwrap-0.1.0-{p.replace('-', '_')}.zip"
                                        for p in PLATFORMS)
    linux = built_zips["constrained_unwrap-0.1.0-linux_x64.zip"]
    with zipfile.ZipFile(linux) as zf:
        names = zf.namelist()
    wheels = sorted(n for n in names if n.endswith(".whl"))
    # Both Pythons for the three dependencies (cvxopt optional), Linux only, no numpy.
    assert len(wheels) == 6
    assert all("x86_64" in w and ("manylinux" in w) for w in wheels)
    assert sum(w.startswith("wheels/scipy-") and "-cp311-cp311-" in w for w in wheels) == 1
    assert not any("numpy" in n for n in names)
    assert not any(n.startswith(("tests/", "tools/", "benchmarks/", ".")) for n in names)
    for module in ("__init__.py", "unwrap.py", "operators/__init__.py", "operators/unwrap.py",
                   "solvers/lscm.py", "bridge/__init__.py"):
        assert module in names, module


# Runs inside a fresh interpreter with BLENDER_USER_RESOURCES pointing at a temporary folder.
_INSTALL_AND_UNWRAP = r'''
import importlib.machinery
import json
import os
import sys

zip_path, out_path = sys.argv[1], sys.argv[2]
ext_site = os.path.join(
    os.environ["BLENDER_USER_RESOURCES"], "extensions", ".local", "lib",
    "python{}.{}".format(*sys.version_info[:2]), "site-packages")


class BundledWheelsOnly:
    """Resolve scipy, xatlas and cvxopt only from the wheels the extension installed.

    A real Blender's Python has neither; the dev venv has both, which would otherwise hide a
    broken or missing bundled wheel.
    """

    def find_spec(self, name, path=None, target=None):
        if name not in ("scipy", "xatlas", "cvxopt"):
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, [ext_site])
        if spec is None:
            raise ModuleNotFoundError(f"{name} not installed from the extension's wheels "
                                      f"into {ext_site}", name=name)
        return spec


preloaded = sorted({"scipy", "xatlas", "cvxopt"} & set(sys.modules))
sys.meta_path.insert(0, BundledWheelsOnly())

import bpy
import numpy as np

res = {"preloaded": preloaded}
res["install"] = sorted(bpy.ops.extensions.package_install_files(
    filepath=zip_path, repo="user_default", enable_on_install=True))
mod_name = "bl_ext.user_default.constrained_unwrap"
res["enabled"] = mod_name in bpy.context.preferences.addons
res["module_file"] = getattr(sys.modules.get(mod_name), "__file__", None)
res["ext_site_listing"] = sorted(os.listdir(ext_site)) if os.path.isdir(ext_site) else None
try:
    bpy.ops.uv.constrained_unwrap.get_rna_type()
    res["operator_registered"] = True
except KeyError:
    res["operator_registered"] = False

for ob in list(bpy.data.objects):
    bpy.data.objects.remove(ob)
bpy.ops.mesh.primitive_grid_add(x_subdivisions=16, y_subdivisions=10, size=2.0, calc_uvs=True)
ob = bpy.context.active_object
me = ob.data
co = np.empty(len(me.vertices) * 3)
me.vertices.foreach_get("co", co)
co = co.reshape(-1, 3)
# Bend the flat grid around a cylinder of radius 1 and lift it along y: a doubly curved patch.
x, y = co[:, 0].copy(), co[:, 1].copy()
co[:, 0] = np.sin(x)
co[:, 2] = (1.0 - np.cos(x)) + 0.15 * y ** 2
me.vertices.foreach_set("co", co.ravel())
me.update()


def read_uv():
    uv = np.empty(len(me.loops) * 2)
    me.uv_layers.active.data.foreach_get("uv", uv)
    return uv.reshape(-1, 2)


uv_before = read_uv()
bpy.ops.object.mode_set(mode="EDIT")
bpy.ops.mesh.select_all(action="SELECT")
res["unwrap"] = sorted(bpy.ops.uv.constrained_unwrap()) if res["operator_registered"] else None
bpy.ops.object.mode_set(mode="OBJECT")
uv_after = read_uv()

loop_start = np.empty(len(me.polygons), dtype=np.int64)
loop_total = np.empty(len(me.polygons), dtype=np.int64)
me.polygons.foreach_get("loop_start", loop_start)
me.polygons.foreach_get("loop_total", loop_total)
# Fan-triangulate every polygon in loop space: (s, s+i, s+i+1) for i = 1 .. k-2.
n_tri = loop_total - 2
first = np.repeat(loop_start, n_tri)
offset = np.arange(n_tri.sum()) - np.repeat(np.cumsum(n_tri) - n_tri, n_tri) + 1
a, b, c = uv_after[first], uv_after[first + offset], uv_after[first + offset + 1]
area = 0.5 * ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))

scipy = sys.modules.get("scipy")
cvxopt = sys.modules.get("cvxopt")
res["backend"] = sys.modules[mod_name + ".solvers.linalg"].backend()
res.update(
    n_triangles=int(len(area)),
    n_quads=int((loop_total == 4).sum()), n_polygons=int(len(loop_total)),
    finite=bool(np.isfinite(uv_after).all()),
    max_change=float(np.abs(uv_after - uv_before).max()),
    uv_min=float(uv_after.min()), uv_max=float(uv_after.max()),
    positive=int((area > 0).sum()), negative=int((area < 0).sum()),
    min_abs_area=float(np.abs(area).min()),
    scipy_file=getattr(scipy, "__file__", None),
    scipy_version=getattr(scipy, "__version__", None),
    cvxopt_file=getattr(cvxopt, "__file__", None),
)
with open(out_path, "w") as fh:
    json.dump(res, fh)
'''


def _linux_wheel_versions(zip_path: Path, python_tag: str) -> dict[str, str]:
    """{distribution: version} of the zip's Linux x64 wheels for one CPython tag (cp311)."""
    with zipfile.ZipFile(zip_path) as zf:
        names = zf.namelist()
    versions: dict[str, list[str]] = {}
    for name in names:
        match = re.fullmatch(rf"wheels/([^-/]+)-([^-]+)-{python_tag}-{python_tag}-"
                             r"manylinux[^/]*x86_64\.whl", name)
        if match:
            versions.setdefault(match.group(1), []).append(match.group(2))
    assert all(len(v) == 1 for v in versions.values()), versions
    return {dist: v[0] for dist, v in versions.items()}


@pytest.mark.slow
@pytest.mark.network
def test_installed_extension_unwraps_with_bundled_wheels(built_zips, tmp_path):
    # The wheels of the Python running this test: cp311 under `make test` / `make test-lts`
    # (Blender 4.2-5.0), cp313 under `make test-next` (Blender 5.1+).
    python_tag = "cp{}{}".format(*sys.version_info[:2])
    linux = built_zips["constrained_unwrap-0.1.0-linux_x64.zip"]
    versions = _linux_wheel_versions(linux, python_tag)
    assert sorted(versions) == ["cvxopt", "scipy", "xatlas"], \
        f"the Linux zip must carry the {python_tag} cvxopt, scipy and xatlas wheels"
    scipy_version = versions["scipy"]
    # The other Python's scipy is a different release (1.14.1 vs 1.17.1): its dist-info in the
    # installed site-packages would mean Blender unpacked a wheel this Python cannot load.
    other_tags = {"cp311", "cp313"} - {python_tag}
    other_scipy = {_linux_wheel_versions(linux, tag).get("scipy") for tag in other_tags}
    assert scipy_version not in other_scipy

    resources = tmp_path / "blender_user"
    resources.mkdir()
    script = tmp_path / "install_and_unwrap.py"
    script.write_text(_INSTALL_AND_UNWRAP)
    out = tmp_path / "result.json"
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(resources),
               BLENDER_USER_CONFIG=str(resources / "config"),
               BLENDER_USER_SCRIPTS=str(resources / "scripts"),
               BLENDER_USER_EXTENSIONS=str(resources / "extensions"))
    env.pop("CU_LINALG", None)      # the automatic backend choice, as a user has it
    # Run outside the repository so the editable `constrained_unwrap` cannot be what loads.
    proc = subprocess.run([sys.executable, str(script), str(linux), str(out)], cwd=tmp_path,
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    res = json.loads(out.read_text())

    assert res["preloaded"] == []
    assert res["install"] == ["FINISHED"]
    assert res["enabled"], proc.stdout[-4000:] + proc.stderr[-4000:]
    # The add-on Blender loaded is the unpacked zip, not the development checkout.
    assert Path(res["module_file"]).parent == resources / "extensions" / "user_default" / \
        "constrained_unwrap"
    # Blender unpacked exactly this Python's wheels into the shared extension site-packages:
    # one dist-info per dependency, of the version of this Python's wheel.
    listing = set(res["ext_site_listing"])
    dist_infos = sorted(n for n in listing if n.endswith(".dist-info"))
    assert dist_infos == [f"cvxopt-{versions['cvxopt']}.dist-info",
                          f"scipy-{scipy_version}.dist-info",
                          f"xatlas-{versions['xatlas']}.dist-info"], dist_infos
    assert "scipy" in listing
    assert any(n.startswith("xatlas.") and f"cpython-{python_tag[2:]}" in n for n in listing), \
        sorted(listing)
    assert res["operator_registered"]
    assert res["unwrap"] == ["FINISHED"], proc.stdout[-4000:] + proc.stderr[-4000:]

    # The solve used the bundled scipy (the venv's copy was unreachable).
    assert res["scipy_file"] is not None
    assert Path(res["scipy_file"]).is_relative_to(resources / "extensions" / ".local")
    assert res["scipy_version"] == scipy_version
    # ... and factored with the bundled cvxopt's CHOLMOD
    assert res["backend"] == "cholmod"
    assert Path(res["cvxopt_file"]).is_relative_to(resources / "extensions" / ".local")

    assert res["n_polygons"] == res["n_quads"] >= 16 * 10
    assert res["n_triangles"] == 2 * res["n_quads"]
    assert res["finite"]
    assert res["max_change"] > 1e-3                     # the UVs were rewritten
    assert -1e-9 <= res["uv_min"] and res["uv_max"] <= 1 + 1e-9   # packed into 0-1
    # No flipped triangle: all UV triangles counter-clockwise, like their 3D faces seen from
    # the normal side, and none degenerate.
    assert res["negative"] == 0 and res["positive"] == res["n_triangles"]
    assert res["min_abs_area"] > 1e-8

"""Build the Blender extension zips (``make build``).

Steps, each of which stops the build with a clear message and exit status 1 on failure:

1. Download every wheel listed in ``blender_manifest.toml`` into ``wheels/`` with
   ``pip download --only-binary`` for the wheel's own platform and Python tag (files already
   there are reused). The manifest's hand-maintained ``wheels`` list is the single source of
   truth: name, version, Python and platform are read from each filename and the file pip
   downloads must be exactly that file.
2. Check the list: for every platform in ``platforms``, every Python Blender runs
   (:data:`PYTHON_VERSIONS`) and every dependency there is exactly one wheel; no wheel is for a
   platform the manifest does not list; numpy is never bundled (Blender ships its own and a
   second copy would shadow it). Blender's builder checks none of this.
3. Build with Blender's own builder (``blender_ext.py build``, shipped in the bpy wheel; it runs
   without a Blender binary), one zip per platform (``--split-platforms``: a user downloads
   ~80 MB instead of all platforms' scipy), or one zip for all with ``--universal``.
4. ``blender_ext.py validate`` on every zip, then check each zip's contents: all package
   modules and exactly the wheels of its platform are in; tests, dev files and numpy are out.

Only the standard library is used, so this runs before anything is installed but pip.
"""

import argparse
import re
import subprocess
import sys
import sysconfig
import time
import tomllib
import zipfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Blender 4.2-5.0 run Python 3.11, Blender 5.1+ run 3.13: every platform needs both.
PYTHON_VERSIONS = ("3.11", "3.13")

# Distributions the extension imports at run time; each must be covered on every platform.
REQUIRED_DISTRIBUTIONS = ("scipy", "xatlas")

# Accelerators the extension uses when they import and does without otherwise (cvxopt: the
# CHOLMOD factorization, SuperLU being the fallback): a platform or Python may lack a wheel,
# but none may have two.
OPTIONAL_DISTRIBUTIONS = ("cvxopt",)

# Distributions that must never be bundled: they would shadow the copy Blender ships.
FORBIDDEN_DISTRIBUTIONS = ("numpy",)

# Top-level paths (files or directories) that are development-only and must stay out of a zip.
DEV_ONLY_PATHS = (
    "tests", "benchmarks", "tools", "dist", "build", "demo_out", "bench_out", ".venv",
    ".venv-lts", ".venv-next", ".git", ".gitignore", ".ci", ".pytest_cache", "Makefile",
    "pyproject.toml", "README.md",
)

# Directories of the source tree that are never part of the shipped package.
NON_PACKAGE_DIRS = {"tests", "benchmarks", "tools", "wheels", "dist", "build", "demo_out",
                    "bench_out"}


class BuildError(Exception):
    """A build step failed; the message says which and why."""


@dataclass(frozen=True)
class Wheel:
    """The parts of a wheel filename (PEP 427) the build needs."""

    filename: str
    distribution: str           # normalised: lower case, runs of -_. replaced by "_"
    version: str
    python_tags: tuple[str, ...]  # e.g. ("cp311",)
    abi_tag: str
    platform_tags: tuple[str, ...]  # e.g. ("manylinux_2_17_x86_64", "manylinux2014_x86_64")

    @property
    def blender_platforms(self) -> set[str]:
        """Blender platform names (``linux-x64`` ...) this wheel installs on; ``{"*"}`` for any."""
        result: set[str] = set()
        for tag in self.platform_tags:
            result |= _blender_platforms_from_wheel_tag(tag)
        return result

    @property
    def python_versions(self) -> set[str]:
        """Python versions (``"3.11"``) among :data:`PYTHON_VERSIONS` this wheel runs on."""
        result: set[str] = set()
        for tag in self.python_tags:
            match = re.fullmatch(r"(?:cp|py)(\d)(\d*)", tag)
            if match is None:
                continue
            major, minor = match.groups()
            for version in PYTHON_VERSIONS:
                v_major, v_minor = version.split(".")
                if v_major != major:
                    continue
                # "py3" runs on every 3.x; abi3 wheels run on their version and newer.
                if (not minor or v_minor == minor
                        or (self.abi_tag == "abi3" and int(v_minor) >= int(minor))):
                    result.add(version)
        return result


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "_", name).lower()


def parse_wheel_filename(filename: str) -> Wheel:
    """Split ``{dist}-{version}(-{build})?-{python}-{abi}-{platform}.whl`` into a :class:`Wheel`.

    Raises
    ------
    BuildError
        The name does not follow the wheel naming convention.
    """
    if not filename.endswith(".whl"):
        raise BuildError(f"not a wheel file name: {filename!r}")
    parts = filename[:-len(".whl")].split("-")
    if len(parts) not in (5, 6):
        raise BuildError(f"wheel file name does not follow PEP 427: {filename!r}")
    distribution, version = parts[0], parts[1]
    python_tag, abi_tag, platform_tag = parts[-3:]
    return Wheel(
        filename=filename,
        distribution=_normalise(distribution),
        version=version,
        python_tags=tuple(python_tag.split(".")),
        abi_tag=abi_tag,
        platform_tags=tuple(platform_tag.split(".")),
    )


def _blender_platforms_from_wheel_tag(tag: str) -> set[str]:
    # Same mapping Blender uses when it picks the wheels to install; the OS/glibc version
    # inside the tag is ignored there too.
    if tag == "any":
        return {"*"}
    if tag.endswith("_universal2") and tag.startswith("macosx_"):
        return {"macos-x64", "macos-arm64"}
    machines = {"x86_64": "x64", "amd64": "x64", "arm64": "arm64", "aarch64": "arm64"}
    for system_prefix, system in (("manylinux", "linux"), ("linux", "linux"),
                                  ("win", "windows"), ("macosx", "macos")):
        if tag.startswith(system_prefix):
            for machine_suffix, machine in machines.items():
                if tag.endswith("_" + machine_suffix):
                    return {f"{system}-{machine}"}
    return {tag}


def check_wheel_coverage(wheel_filenames: list[str], platforms: list[str],
                         python_versions: tuple[str, ...] = PYTHON_VERSIONS,
                         required: tuple[str, ...] = REQUIRED_DISTRIBUTIONS,
                         optional: tuple[str, ...] = OPTIONAL_DISTRIBUTIONS) -> list[str]:
    """Check that a manifest's wheels give every platform exactly one wheel per Python/dependency
    (at most one for an optional dependency).

    Parameters
    ----------
    wheel_filenames : list of str
        Wheel paths or file names as listed in the manifest's ``wheels``.
    platforms : list of str
        The manifest's ``platforms`` (``"linux-x64"``, ...).
    python_versions : tuple of str
        Python versions every platform must be served for.
    required : tuple of str
        Distributions that must be present; any other distribution that appears in the list is
        checked for coverage too, unless it is optional.
    optional : tuple of str
        Distributions that may lack a wheel for some platform or Python (the extension runs
        without them there); two wheels for one slot are still an error.

    Returns
    -------
    list of str
        One message per problem; empty when the list is complete and unambiguous.
    """
    errors: list[str] = []
    wheels = []
    for path in wheel_filenames:
        try:
            wheels.append(parse_wheel_filename(Path(path).name))
        except BuildError as ex:
            errors.append(str(ex))
    if not platforms:
        errors.append("the manifest lists no platforms, so the wheels cannot be checked")

    for wheel in wheels:
        if wheel.distribution in FORBIDDEN_DISTRIBUTIONS:
            errors.append(f"{wheel.filename}: {wheel.distribution} must not be bundled "
                          "(Blender ships its own; a bundled copy would shadow it)")
        extra = wheel.blender_platforms - set(platforms) - {"*"}
        if extra:
            errors.append(f"{wheel.filename}: for platform {', '.join(sorted(extra))}, "
                          "which the manifest's platforms do not list")
        if not wheel.python_versions:
            errors.append(f"{wheel.filename}: runs on none of Python {', '.join(python_versions)}")

    optional_names = set(map(_normalise, optional)) - set(map(_normalise, required))
    distributions = list(dict.fromkeys([*map(_normalise, required),
                                        *(w.distribution for w in wheels)]))
    for distribution in distributions:
        if distribution in FORBIDDEN_DISTRIBUTIONS:
            continue
        for platform in platforms:
            for python in python_versions:
                matching = [w.filename for w in wheels
                            if w.distribution == distribution
                            and python in w.python_versions
                            and (platform in w.blender_platforms or "*" in w.blender_platforms)]
                if not matching and distribution not in optional_names:
                    errors.append(f"no {distribution} wheel for {platform} on Python {python}")
                elif len(matching) > 1:
                    # Blender would extract all of them over each other into one site-packages.
                    errors.append(f"{len(matching)} {distribution} wheels for {platform} on "
                                  f"Python {python} (need exactly one): {', '.join(matching)}")
    return errors


def read_manifest(root: Path) -> dict:
    path = root / "blender_manifest.toml"
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError) as ex:
        raise BuildError(f"cannot read {path}: {ex}") from ex


def download_wheels(root: Path, wheel_paths: list[str], python: str = sys.executable) -> None:
    """Fetch every listed wheel that is not yet on disk with ``pip download``.

    Raises
    ------
    BuildError
        pip failed, or downloaded a different file than the manifest lists (e.g. a newer
        platform variant), which would leave the manifest and the files out of step.
    """
    for rel in wheel_paths:
        target = (root / rel).resolve()
        if target.is_file():
            continue
        wheel = parse_wheel_filename(target.name)
        py_tag = wheel.python_tags[0]
        match = re.fullmatch(r"cp(\d)(\d+)", py_tag)
        if match is None:
            raise BuildError(f"{wheel.filename}: only CPython wheels (cpXY) can be downloaded")
        py_version = f"{match.group(1)}.{match.group(2)}"
        target.parent.mkdir(parents=True, exist_ok=True)
        command = [python, "-m", "pip", "download", "--quiet", "--disable-pip-version-check",
                   "--no-deps", "--only-binary=:all:", "--implementation", "cp",
                   "--python-version", py_version, "--dest", str(target.parent)]
        for tag in wheel.platform_tags:
            command += ["--platform", tag]
        command.append(f"{wheel.distribution}=={wheel.version}")
        print(f"downloading {wheel.filename}", flush=True)
        result = subprocess.run(command, capture_output=True, text=True)
        if result.returncode != 0:
            raise BuildError(f"pip download failed for {wheel.filename}:\n"
                             f"{result.stdout}{result.stderr}")
        if not target.is_file():
            got = sorted(p.name for p in target.parent.glob(f"{wheel.distribution}-"
                                                             f"{wheel.version}-*.whl"))
            raise BuildError(f"pip did not produce {wheel.filename} (found: {', '.join(got)}); "
                             "update the manifest's wheels list to the file pip picks")


def check_wheel_files(root: Path, wheel_paths: list[str]) -> list[str]:
    """Every wheel the manifest lists exists on disk and is a readable zip."""
    errors = []
    for rel in wheel_paths:
        path = root / rel
        if not path.is_file():
            errors.append(f"listed wheel missing on disk: {rel}")
        elif not zipfile.is_zipfile(path):
            errors.append(f"listed wheel is not a valid zip file: {rel}")
    return errors


def find_blender_ext() -> Path:
    """Locate ``blender_ext.py`` inside the bpy wheel of the running interpreter."""
    site = Path(sysconfig.get_paths()["purelib"])
    found = sorted(site.glob("bpy/*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise BuildError(f"Blender's builder blender_ext.py not found under {site}/bpy; "
                         "run through the project venv (make build)")
    return found[-1]


def run_builder(blender_ext: Path, args: list[str]) -> str:
    result = subprocess.run([sys.executable, str(blender_ext), *args],
                            capture_output=True, text=True)
    output = (result.stdout + result.stderr).strip()
    if result.returncode != 0:
        raise BuildError(f"blender_ext.py {args[0]} failed:\n{output}")
    return output


def package_modules(root: Path) -> list[str]:
    """Zip paths of every Python module of the shipped package (root and package dirs)."""
    modules = [p.name for p in root.glob("*.py")]
    for directory in sorted(p for p in root.iterdir() if p.is_dir()):
        if directory.name.startswith(".") or directory.name in NON_PACKAGE_DIRS:
            continue
        if not (directory / "__init__.py").is_file():
            continue
        modules += [p.relative_to(root).as_posix() for p in directory.rglob("*.py")
                    if "__pycache__" not in p.parts]
    return sorted(modules)


def check_zip(zip_path: Path, modules: list[str], expected_wheels: list[str]) -> list[str]:
    """Contents of a built zip: modules and exactly the expected wheels in, dev files out.

    Parameters
    ----------
    zip_path : Path
        The built extension archive.
    modules : list of str
        Zip paths of package modules that must be present.
    expected_wheels : list of str
        Wheel paths (as in the manifest, ``./wheels/x.whl``) that must be present, no others.
    """
    errors = []
    with zipfile.ZipFile(zip_path) as zf:
        names = set(zf.namelist())
    if "blender_manifest.toml" not in names:
        errors.append("blender_manifest.toml missing")
    for module in modules:
        if module not in names:
            errors.append(f"package module missing: {module}")
    for name in sorted(names):
        top = name.split("/", 1)[0]
        if top in DEV_ONLY_PATHS or top.startswith("requirements") or top.endswith(".egg-info"):
            errors.append(f"development file in zip: {name}")
        if "__pycache__/" in name or name.endswith(".pyc"):
            errors.append(f"bytecode in zip: {name}")
        if top in FORBIDDEN_DISTRIBUTIONS or (
                name.endswith(".whl") and
                parse_wheel_filename(Path(name).name).distribution in FORBIDDEN_DISTRIBUTIONS):
            errors.append(f"numpy in zip: {name}")
    zipped_wheels = {n for n in names if n.endswith(".whl")}
    wanted = {w.removeprefix("./") for w in expected_wheels}
    for missing in sorted(wanted - zipped_wheels):
        errors.append(f"wheel missing from zip: {missing}")
    for extra in sorted(zipped_wheels - wanted):
        errors.append(f"unexpected wheel in zip: {extra}")
    return [f"{zip_path.name}: {e}" for e in errors]


def build(root: Path, output_dir: Path, universal: bool = False,
          download: bool = True) -> list[Path]:
    """Run all steps; return the built zips.

    Raises
    ------
    BuildError
        Any step failed.
    """
    manifest = read_manifest(root)
    wheel_paths = list(manifest.get("wheels", []))
    platforms = list(manifest.get("platforms", []))

    errors = check_wheel_coverage(wheel_paths, platforms)
    if errors:
        raise BuildError("the manifest's wheels do not cover its platforms:\n  "
                         + "\n  ".join(errors))
    if download:
        download_wheels(root, wheel_paths)
    errors = check_wheel_files(root, wheel_paths)
    if errors:
        raise BuildError("\n  ".join(["wheels missing:", *errors]))

    blender_ext = find_blender_ext()
    output_dir.mkdir(parents=True, exist_ok=True)
    stem = f"{manifest['id']}-{manifest['version']}"
    for old in output_dir.glob(f"{stem}*.zip"):
        old.unlink()   # a stale zip of a platform no longer listed must not look current
    args = ["build", "--source-dir", str(root), "--output-dir", str(output_dir)]
    if not universal:
        args.append("--split-platforms")
    print(run_builder(blender_ext, args), flush=True)

    if universal:
        targets = {output_dir / f"{stem}.zip": wheel_paths}
    else:
        targets = {}
        for platform in platforms:
            zip_path = output_dir / f"{stem}-{platform.replace('-', '_')}.zip"
            targets[zip_path] = [
                w for w in wheel_paths
                if {platform, "*"} & parse_wheel_filename(Path(w).name).blender_platforms]
    modules = package_modules(root)
    errors = []
    for zip_path, expected in targets.items():
        if not zip_path.is_file():
            errors.append(f"builder did not write {zip_path}")
            continue
        run_builder(blender_ext, ["validate", str(zip_path)])
        errors += check_zip(zip_path, modules, expected)
    if errors:
        raise BuildError("\n  ".join(["built zip is wrong:", *errors]))
    return list(targets)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--output-dir", type=Path, default=ROOT / "dist")
    parser.add_argument("--universal", action="store_true",
                        help="one zip with every platform's wheels instead of one per platform")
    parser.add_argument("--no-download", action="store_true",
                        help="use only the wheels already in wheels/ (offline)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    try:
        zips = build(ROOT, args.output_dir.resolve(), universal=args.universal,
                     download=not args.no_download)
    except BuildError as ex:
        print(f"build_extension: error: {ex}", file=sys.stderr)
        return 1
    for zip_path in zips:
        print(f"built {zip_path} ({zip_path.stat().st_size / 2**20:.1f} MiB), validated")
    print(f"build took {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())

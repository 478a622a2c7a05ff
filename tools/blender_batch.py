"""Entry script for ``blender -b --factory-startup --python-exit-code 1 --python
tools/blender_batch.py -- INPUT... --out DIR ...``.

Which code runs, in this order, printed on one line to stderr:

1. the installed extension, ``bl_ext.<repo>.constrained_unwrap`` (installed with
   ``blender --command extension install-file ZIP --repo user_default --enable``), with the
   wheels it brings;
2. the repository this script belongs to (``tools/..``, recognized by its
   ``blender_manifest.toml``), whatever its folder is called;
3. ``constrained_unwrap`` as Python finds it (an installed package).

The arguments after ``--`` go to the batch command unchanged; the inputs run in Blender's own
process (its Python cannot start workers with a ``bpy`` of their own), so a farm splits the
inputs over Blender processes instead (``farm/constrained_unwrap.js``).
"""
import importlib
import importlib.util
import os
import pkgutil
import sys

PACKAGE = "constrained_unwrap"


def _installed_extension():
    """The batch module of the installed extension and its package name, or None."""
    try:
        import bl_ext
    except ImportError:
        return None
    # Blender registers each repository as the module bl_ext.<repo> (its __path__ the
    # repository's folder); a plain package on the path lists them as its subfolders.
    repos = {k.split(".")[1] for k in sys.modules if k.count(".") >= 1 and
             k.startswith("bl_ext.")}
    repos |= {m.name for m in pkgutil.iter_modules(getattr(bl_ext, "__path__", []))}
    for repo in sorted(repos):
        name = f"bl_ext.{repo}.{PACKAGE}"
        try:
            if importlib.util.find_spec(name) is None:
                continue
        except ImportError:
            continue
        return importlib.import_module(f"{name}.batch"), name
    return None


def _repository():
    """The batch module of the repository holding this script, imported under the package
    name whatever its folder is called, or None when the script is not in one."""
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if not os.path.isfile(os.path.join(repo, "blender_manifest.toml")):
        return None
    if PACKAGE not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            PACKAGE, os.path.join(repo, "__init__.py"), submodule_search_locations=[repo])
        module = importlib.util.module_from_spec(spec)
        sys.modules[PACKAGE] = module
        spec.loader.exec_module(module)
    package = sys.modules[PACKAGE]
    if os.path.realpath(os.path.dirname(package.__file__)) != os.path.realpath(repo):
        return None   # another constrained_unwrap was imported first: say so below
    return importlib.import_module(f"{PACKAGE}.batch"), repo


def import_batch():
    """(batch module, a sentence saying which code it is)."""
    found = _installed_extension()
    if found is not None:
        folder = os.path.dirname(os.path.dirname(found[0].__file__))
        return found[0], f"installed extension {found[1]} ({folder})"
    found = _repository()
    if found is not None:
        return found[0], f"repository {found[1]}"
    batch = importlib.import_module(f"{PACKAGE}.batch")
    return batch, f"package {os.path.dirname(os.path.dirname(batch.__file__))}"


if __name__ == "__main__":
    module, source = import_batch()
    print(f"constrained_unwrap batch: using the {source}", file=sys.stderr, flush=True)
    sys.exit(module.main(inside_blender=True))

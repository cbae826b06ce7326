"""A PEP 517 build backend for the jointlab client, standard library only.

Why it exists: `pip install` builds a package in an isolated environment and downloads the
backend named in pyproject.toml (setuptools, flit...) into it. Offline, that download fails.
This backend lives in the source tree (`backend-path`), needs nothing (`requires = []`), and
writes a pure-Python wheel of the `jointlab` package itself:

    python3 -m venv venv && venv/bin/pip install ./clients/python          # offline
    venv/bin/pip install -e ./clients/python                               # editable

Hooks: build_wheel, build_sdist, build_editable (PEP 660: a .pth file naming the source
tree), prepare_metadata_for_build_wheel/_editable and the get_requires_for_build_* hooks.
The metadata comes from pyproject.toml's [project] table; the version from
jointlab/__init__.py (`__version__`).
"""

import base64
import hashlib
import io
import os
import re
import tarfile
import time
import zipfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = "jointlab"
WHEEL_TAG = "py3-none-any"


# ---- pyproject.toml ------------------------------------------------------------------------


def _parse_toml_subset(text):
    """The subset of TOML this project's pyproject.toml uses: [tables], `key = "string"`,
    `key = ["a", "b"]` (one line), comments. For Pythons without tomllib (before 3.11)."""
    doc = {}
    table = doc
    for raw in text.splitlines():
        line = _strip_comment(raw).strip()
        if not line:
            continue
        if line.startswith("[") and line.endswith("]"):
            table = doc
            for part in line.strip("[]").split("."):
                table = table.setdefault(part.strip(), {})
            continue
        key, _, value = line.partition("=")
        key, value = key.strip().strip('"'), value.strip()
        if value.startswith("["):
            table[key] = re.findall(r'"((?:[^"\\]|\\.)*)"', value)
        elif value.startswith('"'):
            table[key] = value[1:-1]
        elif value in ("true", "false"):
            table[key] = value == "true"
        else:
            table[key] = value
    return doc


def _strip_comment(line):
    """The line without a trailing # comment that is outside double quotes."""
    quoted = False
    for i, ch in enumerate(line):
        if ch == '"':
            quoted = not quoted
        elif ch == "#" and not quoted:
            return line[:i]
    return line


def _pyproject():
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        data = f.read()
    try:
        import tomllib  # Python 3.11+
    except ImportError:
        return _parse_toml_subset(data.decode("utf-8"))
    return tomllib.loads(data.decode("utf-8"))


def _version():
    with open(os.path.join(ROOT, PACKAGE, "__init__.py"), encoding="utf-8") as f:
        m = re.search(r'^__version__\s*=\s*"([^"]+)"', f.read(), re.M)
    if not m:
        raise RuntimeError("jointlab/__init__.py has no __version__")
    return m.group(1)


def _metadata():
    """The core metadata (METADATA / PKG-INFO) as text."""
    project = _pyproject().get("project", {})
    name, version = project.get("name", PACKAGE), _version()
    lines = [
        "Metadata-Version: 2.1",
        "Name: " + name,
        "Version: " + version,
        "Summary: " + project.get("description", ""),
    ]
    if project.get("requires-python"):
        lines.append("Requires-Python: " + project["requires-python"])
    for dep in project.get("dependencies", []):
        lines.append("Requires-Dist: " + dep)
    for extra, deps in sorted(project.get("optional-dependencies", {}).items()):
        lines.append("Provides-Extra: " + extra)
        for dep in deps:
            lines.append('Requires-Dist: %s ; extra == "%s"' % (dep, extra))
    body = ""
    readme = project.get("readme")
    if readme and os.path.exists(os.path.join(ROOT, readme)):
        lines.append("Description-Content-Type: text/markdown")
        with open(os.path.join(ROOT, readme), encoding="utf-8") as f:
            body = "\n" + f.read()
    return name, version, "\n".join(lines) + "\n" + body


def _dist_name(name):
    return re.sub(r"[-_.]+", "_", name).lower()


# ---- wheels --------------------------------------------------------------------------------


def _package_files():
    """(archive path, file path) of every file of the package (no caches)."""
    out = []
    base = os.path.join(ROOT, PACKAGE)
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if d != "__pycache__")
        for fn in sorted(filenames):
            if fn.endswith((".pyc", ".pyo")):
                continue
            full = os.path.join(dirpath, fn)
            out.append((os.path.relpath(full, ROOT).replace(os.sep, "/"), full))
    return out


def _record_line(path, data):
    digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
    return "%s,sha256=%s,%d" % (path, digest, len(data))


def _dist_info_files(metadata_text):
    wheel = (
        "Wheel-Version: 1.0\n"
        "Generator: jointlab_build\n"
        "Root-Is-Purelib: true\n"
        "Tag: %s\n" % WHEEL_TAG
    )
    return {"METADATA": metadata_text, "WHEEL": wheel, "top_level.txt": PACKAGE + "\n"}


def _write_wheel(wheel_directory, entries):
    """A wheel of `entries` ((archive path, bytes)) plus the dist-info; returns its file name."""
    name, version, metadata_text = _metadata()
    dist = "%s-%s" % (_dist_name(name), version)
    info = dist + ".dist-info"
    filename = "%s-%s.whl" % (dist, WHEEL_TAG)
    for fn, text in _dist_info_files(metadata_text).items():
        entries.append((info + "/" + fn, text.encode("utf-8")))
    records = [_record_line(p, d) for p, d in entries] + [info + "/RECORD,,"]
    entries.append((info + "/RECORD", ("\n".join(records) + "\n").encode("utf-8")))
    os.makedirs(wheel_directory, exist_ok=True)
    stamp = _zip_time()
    with zipfile.ZipFile(os.path.join(wheel_directory, filename), "w", zipfile.ZIP_DEFLATED) as z:
        for path, data in entries:
            zi = zipfile.ZipInfo(path, stamp)
            zi.external_attr = 0o644 << 16
            zi.compress_type = zipfile.ZIP_DEFLATED
            z.writestr(zi, data)
    return filename


def _zip_time():
    # Reproducible builds: SOURCE_DATE_EPOCH when set; zip cannot hold dates before 1980.
    t = int(os.environ.get("SOURCE_DATE_EPOCH", "315532800"))
    return time.gmtime(max(t, 315532800))[:6]


def _prepare_metadata(metadata_directory):
    name, version, metadata_text = _metadata()
    info = "%s-%s.dist-info" % (_dist_name(name), version)
    target = os.path.join(metadata_directory, info)
    os.makedirs(target, exist_ok=True)
    for fn, text in _dist_info_files(metadata_text).items():
        with open(os.path.join(target, fn), "w", encoding="utf-8") as f:
            f.write(text)
    return info


def get_requires_for_build_wheel(config_settings=None):
    return []


def get_requires_for_build_sdist(config_settings=None):
    return []


def get_requires_for_build_editable(config_settings=None):
    return []


def prepare_metadata_for_build_wheel(metadata_directory, config_settings=None):
    return _prepare_metadata(metadata_directory)


def prepare_metadata_for_build_editable(metadata_directory, config_settings=None):
    return _prepare_metadata(metadata_directory)


def build_wheel(wheel_directory, config_settings=None, metadata_directory=None):
    entries = []
    for path, full in _package_files():
        with open(full, "rb") as f:
            entries.append((path, f.read()))
    return _write_wheel(wheel_directory, entries)


def build_editable(wheel_directory, config_settings=None, metadata_directory=None):
    # A .pth file puts the source tree on sys.path: edits take effect without reinstalling.
    pth = ("__editable__.%s.pth" % PACKAGE, (ROOT + "\n").encode("utf-8"))
    return _write_wheel(wheel_directory, [pth])


def build_sdist(sdist_directory, config_settings=None):
    name, version, metadata_text = _metadata()
    base = "%s-%s" % (_dist_name(name), version)
    filename = base + ".tar.gz"
    os.makedirs(sdist_directory, exist_ok=True)
    files = [("pyproject.toml", os.path.join(ROOT, "pyproject.toml"))]
    for extra in ("README.md",):
        if os.path.exists(os.path.join(ROOT, extra)):
            files.append((extra, os.path.join(ROOT, extra)))
    files.append(("build_backend/jointlab_build.py", os.path.abspath(__file__)))
    files += _package_files()
    tests = os.path.join(ROOT, "tests")
    if os.path.isdir(tests):
        for fn in sorted(os.listdir(tests)):
            if fn.endswith(".py"):
                files.append(("tests/" + fn, os.path.join(tests, fn)))
    mtime = int(os.environ.get("SOURCE_DATE_EPOCH", "0"))

    def add(tar, arcname, data):
        ti = tarfile.TarInfo(base + "/" + arcname)
        ti.size, ti.mtime, ti.mode = len(data), mtime, 0o644
        tar.addfile(ti, io.BytesIO(data))

    with tarfile.open(os.path.join(sdist_directory, filename), "w:gz", format=tarfile.PAX_FORMAT) as t:
        add(t, "PKG-INFO", metadata_text.encode("utf-8"))
        for arcname, full in files:
            with open(full, "rb") as f:
                add(t, arcname, f.read())
    return filename

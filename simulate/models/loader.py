"""Models from declaration files: generated once by the builder, then imported from a cache.

A declaration file (``MODEL = Mechanism(...)``, see ``simulate.models.builder``) is turned
into a plain Python module once per version of that file and of the builder: the module
is written into the cache folder under a name that carries a hash of both, and imported
from there. A valid cache entry is imported without running the declaration, so sympy is
not even imported; numba's ``cache=True`` works on the generated functions since they
live in a file of their own.

The cache folder is ``$DRIFTLAB_CACHE``, else the user's cache folder
(``$XDG_CACHE_HOME/driftlab`` or ``~/.cache/driftlab``), else (when neither can be used)
``driftlab-UID`` in the system's temporary directory, else a new private folder there for
this process alone. A folder is used only when it is owned by the user and nobody else may
write to it (created 0700); a module is imported from it only when it too is the user's
and writable by nobody else: whoever could write there could run code as the user. The
built-in models' modules are never taken from a cache: they are generated beside their
declarations (``__generated__``, trusted as the package is), or, where the package cannot
be written, into this process's private folder. Entries are written under a temporary
name and renamed, so concurrent processes never see half a module.

Installed packages provide models through the entry point group ``driftlab.models``: each
entry point names a module whose ``MODEL`` is a ``Mechanism`` (``pkg.models.hoop``), or
the path of a declaration file.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import re
import stat
import sys
import tempfile
import traceback
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import TYPE_CHECKING

from simulate.errors import UsageError
from simulate.models.base import Model

if TYPE_CHECKING:
    from importlib.metadata import EntryPoint

ENTRY_POINT_GROUP = "driftlab.models"
CACHE_ENV = "DRIFTLAB_CACHE"
# the builder's own source is part of every key: a change to the code generation regenerates
BUILDER_SOURCE = Path(__file__).with_name("builder.py")

_loaded: dict[Path, Model] = {}  # one Model per generated module and process


def load(path: str | Path, *, built_in: bool = False) -> Model:
    """The model declared in the file ``path``; ``UsageError`` naming the file if it has a
    mistake. A ``built_in`` model's module is kept beside its declaration, not in the cache."""
    path = Path(path)
    declaration = _read_declaration(path)
    key = hashlib.sha256(declaration + b"\0" + BUILDER_SOURCE.read_bytes()).hexdigest()[:24]
    stem = re.sub(r"[^0-9a-zA-Z_]", "_", path.stem)
    generated = (_built_in_dir(path.parent) if built_in else cache_dir()) / f"{stem}_{key}.py"
    if generated not in _loaded:
        if not trusted_file(generated):
            with _said_if_slow(f"deriving the model of {path} (sympy; once per version of the file)"):
                source = generate(path, declaration)
            _write_atomically(generated, source)
        _loaded[generated] = _import(stem, generated).MODEL
    return _loaded[generated]


MAX_DECLARATION = 10 * 2**20  # bytes: a declaration is a few KB; /dev/zero behind a .py name is not one


def _read_declaration(path: Path) -> bytes:
    """The bytes of a declaration file, which must be a regular file of at most
    ``MAX_DECLARATION`` bytes: a device would be read for ever, a FIFO would block."""
    try:  # non-blocking: opening a FIFO for reading would wait for a writer
        descriptor = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as error:
        raise UsageError(f"{path}: cannot read the model file: {error.strerror}") from None
    with os.fdopen(descriptor, "rb") as file:
        if not stat.S_ISREG(os.fstat(descriptor).st_mode):
            raise UsageError(f"{path}: not a regular file (a model file is Python source)")
        try:
            declaration = file.read(MAX_DECLARATION + 1)
        except OSError as error:
            raise UsageError(f"{path}: cannot read the model file: {error.strerror}") from None
    if len(declaration) > MAX_DECLARATION:
        raise UsageError(f"{path}: larger than {MAX_DECLARATION // 2**20} MB: not a model declaration")
    return declaration


SLOW_S = 2.0  # a derivation that takes longer says so on stderr, with a bar of its steps


@contextmanager
def _said_if_slow(what: str):
    """Say ``what`` on stderr, and then how long it took, if the block takes more than
    ``SLOW_S`` and stderr is a terminal: a user waiting on a silent terminal cannot tell work
    from a hang (a script's stderr keeps its one line per error)."""
    import threading
    import time

    if not sys.stderr.isatty():
        yield
        return
    started, done = time.monotonic(), threading.Event()

    def notice():
        if not done.wait(SLOW_S):
            from tqdm import tqdm  # its write: a line above the builder's bar, not into it

            tqdm.write(f"simulate: {what}...", file=sys.stderr)
            done.wait()
            print(f"simulate: derived in {time.monotonic() - started:.0f} s", file=sys.stderr, flush=True)

    thread = threading.Thread(target=notice, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()


def generate(path: Path, declaration: bytes) -> str:
    """Run the declaration file and return the source of its generated module, checked:
    it compiles, and its default initial state makes every recorded residual vanish."""
    from simulate.models import builder  # sympy: only when a declaration is new or has changed

    namespace = {"__name__": "__driftlab_model__", "__file__": str(path)}
    try:
        exec(compile(declaration, str(path), "exec"), namespace)
        source = builder.module_source(builder.declared_mechanism(namespace), origin=str(path), progress=None,
                                       delay=SLOW_S)  # its steps on a bar, on a terminal, once it is slow
    except SyntaxError as error:
        raise UsageError(f"{path}:{error.lineno}: syntax error: {error.msg}") from None
    except UsageError as error:
        raise UsageError(f"{path}{_line_in(path, error)}: {error}") from None
    except SystemExit as error:  # sys.exit() in the file: it would end the process without a word
        raise UsageError(f"{path}{_line_in(path, error)}: the model file called sys.exit({error.code!r}) "
                         "(a declaration must define MODEL, not exit)") from None
    except Exception as error:  # the user's file raised: say where and what, in one line
        raise UsageError(f"{path}{_line_in(path, error)}: {type(error).__name__}: {error}") from None
    generated: dict = {}
    exec(compile(source, str(path), "exec"), generated)
    model = generated["MODEL"]
    try:  # the recorded residuals too must vanish at the default initial state
        model.consistent_initial_state(model.parameter_vector({}), {})
    except UsageError as error:
        raise UsageError(f"{path}: default {error}") from None
    return source


def _line_in(path: Path, error: BaseException) -> str:
    """``:<line>`` of the declaration file where ``error`` was raised, if it was."""
    lines = [frame.lineno for frame in traceback.extract_tb(error.__traceback__) if frame.filename == str(path)]
    return f":{lines[-1]}" if lines else ""


@cache
def cache_dir(kind: str = "models") -> Path:
    """The first of the cache folders that is safe to use, its subfolder ``kind``: the
    generated ``models``, or the ``kernels`` that ``simulate.kernels.llvm`` compiles."""
    home = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "driftlab"
    candidates = [Path(os.environ[CACHE_ENV])] if os.environ.get(CACHE_ENV) else [home]
    candidates.append(Path(tempfile.gettempdir()) / f"driftlab-{os.getuid()}")
    for folder in candidates:
        if _private_folder(folder) and _private_folder(folder / kind):
            return folder / kind
    return _process_dir() / kind  # every candidate is someone else's, or open to others


def _private_folder(folder: Path) -> bool:
    """``folder`` exists (made 0700 if it did not) and is the user's alone to write."""
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        status = folder.stat()
    except OSError:
        return False
    return (stat.S_ISDIR(status.st_mode) and status.st_uid == os.getuid() and not status.st_mode & 0o022
            and os.access(folder, os.W_OK | os.X_OK))


def trusted_file(path: Path) -> bool:
    """``path`` is a regular file of the user's (or root's) that nobody else may write."""
    try:
        status = path.lstat()
    except OSError:
        return False
    return stat.S_ISREG(status.st_mode) and status.st_uid in (os.getuid(), 0) and not status.st_mode & 0o022


@cache
def _process_dir() -> Path:
    """A new folder of this process's own (0700, a random name), removed at exit."""
    import atexit
    import shutil

    folder = Path(tempfile.mkdtemp(prefix="driftlab-"))
    for kind in ("models", "kernels", "built-in"):
        (folder / kind).mkdir(mode=0o700)
    atexit.register(shutil.rmtree, folder, ignore_errors=True)
    return folder


@cache
def _built_in_dir(package: Path) -> Path:
    """Where the built-in models' modules are kept: ``__generated__`` beside their
    declarations if the package may be written there, else this process's own folder."""
    folder = package / "__generated__"
    try:
        folder.mkdir(mode=0o755, exist_ok=True)
        status = folder.stat()
    except OSError:
        return _process_dir() / "built-in"
    if (status.st_uid in (os.getuid(), 0) and not status.st_mode & 0o022
            and os.access(folder, os.W_OK | os.X_OK)):
        return folder
    return _process_dir() / "built-in"


def _write_atomically(path: Path, text: str) -> None:
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        temporary.unlink(missing_ok=True)
        with open(os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644), "w") as file:
            file.write(text)
        os.replace(temporary, path)
    finally:
        temporary.unlink(missing_ok=True)


def _import(stem: str, path: Path):
    """The generated module at ``path``, named after its content: numba's cache refers to a
    compiled function's module by name, and a name that follows the content (not the key,
    which changes with the builder's source even when the code it prints does not) stays
    valid for every cache entry that was compiled from that same code."""
    name = f"driftlab_model_{stem}_{hashlib.sha256(path.read_bytes()).hexdigest()[:24]}"
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


# ---------------------------------------------------------------- entry points


def entry_points() -> dict[str, EntryPoint]:
    """The models installed packages provide, by entry point name."""
    import importlib.metadata  # here: scanning the installed packages costs ~0.1 s, which --help need not pay

    return {point.name: point for point in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def load_entry_point(point: EntryPoint) -> Model:
    """The model of an entry point: a module's declaration file, or a declaration's path."""
    if point.value.endswith(".py"):
        return load(point.value)
    try:
        spec = importlib.util.find_spec(point.module)  # finds the file; the module itself is not run
    except (ImportError, ValueError) as error:
        spec, reason = None, str(error)
    else:
        reason = "no such module"
    if spec is None or not spec.origin or not spec.origin.endswith(".py"):
        raise UsageError(f"entry point {point.name!r} ({ENTRY_POINT_GROUP}): cannot find the module "
                         f"{point.value!r}: {reason}")
    return load(spec.origin)


__all__ = ["ENTRY_POINT_GROUP", "cache_dir", "entry_points", "load", "load_entry_point", "trusted_file"]

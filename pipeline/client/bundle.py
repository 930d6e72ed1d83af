"""One self-contained page from ES modules: three.js from npm plus this project's client scripts.

Why a bundler of our own: report.html must work opened from ``file://`` with no network,
where a browser neither fetches files nor resolves an import map to relative paths.  So
every module of the graph is inlined as base64 with its import specifiers replaced by
placeholders, and a small boot script turns each into a ``blob:`` URL in dependency order
(leaves first), substituting the placeholders with its dependencies' URLs.  Decoder files
the loaders fetch by path (the Basis transcoder, the Draco decoder) are inlined the same way
and reached through a ``LoadingManager`` URL modifier (``avatar_client.js``).  The browser
harness uses the very same page, so a test of the harness is a test of the report's viewer.

three.js is never copied into the repository: it is read from its npm package at run time,
``$AVATAR_PIPELINE_THREEJS`` (the package folder) or the cache folder that ``.ci/run``
installs it into.
"""

from __future__ import annotations

import base64
import json
import os
import re
from pathlib import Path

#: three.js release the harness and the viewer are written and measured against (npm ``three``).
THREE_VERSION = "0.187.0"
#: where ``.ci/run`` installs ``three`` and ``playwright-core`` (npm ``--prefix``).
CACHE = Path(os.environ.get("AVATAR_PIPELINE_CACHE", Path.home() / ".cache" / "avatar-pipeline")) / "threejs"
#: this project's own client scripts (package data).
CLIENT_JS = Path(__file__).resolve().parents[1] / "data" / "client"

# a static import/export at the start of a line (comments in three.js quote imports after " * ")
_SPEC = re.compile(r"""^([ \t]*(?:(?:import|export)\b[^'"\n;]*?\bfrom[ \t]*|import[ \t]*|\}[ \t]*from[ \t]*))(['"])([^'"\n]+)\2""", re.M)
_PLACEHOLDER = "__AP_MOD_{}__"

#: decoder files the loaders fetch by path, keyed by the path the page asks for.
DECODERS = {
    "ktx2": {"basis/basis_transcoder.js": "examples/jsm/libs/basis/basis_transcoder.js",
             "basis/basis_transcoder.wasm": "examples/jsm/libs/basis/basis_transcoder.wasm"},
    "draco": {"draco/draco_wasm_wrapper.js": "examples/jsm/libs/draco/draco_wasm_wrapper.js",
              "draco/draco_decoder.wasm": "examples/jsm/libs/draco/draco_decoder.wasm"},
}


class ClientUnavailable(RuntimeError):
    """The real client cannot run here; the message says what is missing and how to install it."""


def three_dir() -> Path:
    """The npm ``three`` package folder: ``$AVATAR_PIPELINE_THREEJS``, else the cache.

    Raises :class:`ClientUnavailable` naming both places, so a report or a skipped test
    says how to get it.
    """
    env = os.environ.get("AVATAR_PIPELINE_THREEJS")
    cand = Path(env) if env else CACHE / "node_modules" / "three"
    if (cand / "build" / "three.module.js").is_file():
        return cand
    where = f"$AVATAR_PIPELINE_THREEJS={env}" if env else str(cand)
    raise ClientUnavailable(f"three.js not found at {where} (install: npm install --prefix {CACHE} three@{THREE_VERSION})")


def three_version(three: Path) -> str:
    return json.loads((three / "package.json").read_text())["version"]


def _resolve(spec: str, importer: Path, three: Path) -> Path:
    """File of an import specifier: ``three``, ``three/addons/...``, ``avatar-client/...`` or relative."""
    if spec == "three":
        return three / "build" / "three.module.js"
    if spec.startswith("three/addons/"):
        return three / "examples" / "jsm" / spec[len("three/addons/"):]
    if spec.startswith("avatar-client/"):
        return CLIENT_JS / spec[len("avatar-client/"):]
    if spec.startswith("."):
        return (importer.parent / spec).resolve()
    raise ValueError(f"{importer}: cannot inline import {spec!r}")


def _pseudo_url(path: Path, three: Path) -> str:
    """A hierarchical stand-in for a module's ``import.meta.url``.

    A ``blob:`` URL cannot be a base for ``new URL('../libs/x.wasm', import.meta.url)``, which
    the loaders evaluate on import; their default decoder URLs then resolve (to a host that
    never answers) instead of throwing, and the page sets the decoder paths it inlined.
    """
    rel = path.relative_to(three) if path.is_relative_to(three) else Path("avatar-client") / path.name
    return f"https://three.invalid/{rel.as_posix()}"


def module_graph(entry: str, three: Path) -> list[tuple[Path, str]]:
    """``(file, source with placeholders)`` of every module ``entry`` needs, dependencies first.

    A placeholder's number is its module's position in this list, which is also the order
    the boot script creates their URLs in.
    """
    order: list[Path] = []
    texts: dict[Path, str] = {}

    def visit(path: Path) -> None:
        if path in texts:
            if path not in order:
                raise ValueError(f"import cycle through {path}: its placeholder could not be resolved")
            return
        texts[path] = ""  # in progress
        src = path.read_text(encoding="utf-8")
        deps = []
        for m in _SPEC.finditer(src):
            dep = _resolve(m.group(3), path, three)
            visit(dep)
            deps.append(dep)
        it = iter(deps)
        src = _SPEC.sub(lambda m: f"{m.group(1)}{m.group(2)}{_PLACEHOLDER.format(order.index(next(it)))}{m.group(2)}", src)
        texts[path] = src.replace("import.meta.url", json.dumps(_pseudo_url(path, three)))
        order.append(path)

    visit(_resolve(entry, CLIENT_JS / "entry.js", three))
    return [(p, texts[p]) for p in order]


def _b64(data: bytes) -> str:
    return base64.b64encode(data).decode("ascii")


def _json_script(id_: str, obj) -> str:
    """A JSON data block; ``</`` escaped so no payload can close the script element."""
    text = json.dumps(obj).replace("</", "<\\/")
    return f'<script type="application/json" id="{id_}">{text}</script>'


_BOOT = """<script>
(async () => {
  const bytes = async (b) => new Uint8Array(await (await fetch('data:application/octet-stream;base64,' + b)).arrayBuffer());
  const read = (id) => JSON.parse(document.getElementById(id).textContent);
  const assets = {};
  for (const [k, b] of Object.entries(read('ap-assets'))) assets[k] = URL.createObjectURL(new Blob([await bytes(b)]));
  window.AP_ASSETS = assets;
  window.AP_DATA = read('ap-data');
  const urls = [], dec = new TextDecoder();
  for (const b of read('ap-modules')) {
    const text = dec.decode(await bytes(b)).replace(/__AP_MOD_(\\d+)__/g, (_, i) => urls[+i]);
    urls.push(URL.createObjectURL(new Blob([text], { type: 'text/javascript' })));
  }
  await import(urls[urls.length - 1]);
})().catch((e) => { window.harnessError = String(e && e.stack || e); console.error('client boot failed: ' + window.harnessError); });
</script>"""


def inline_scripts(entry: str, *, decoders: tuple[str, ...] = ("ktx2", "draco"), data: dict | None = None) -> str:
    """The ``<script>`` elements that run ``entry`` (an ``avatar-client/...`` module) offline.

    ``decoders`` picks which fetched decoder files to inline (a page that will not meet
    KTX2 or Draco saves their ~0.6 / 0.3 MB); ``data`` is JSON the page reads as
    ``window.AP_DATA`` (base64 strings stay strings: the page decodes what it needs).
    """
    three = three_dir()
    mods = [_b64(text.encode("utf-8")) for _, text in module_graph(entry, three)]
    assets = {k: _b64((three / rel).read_bytes()) for d in decoders for k, rel in DECODERS[d].items()}
    return "\n".join([_json_script("ap-modules", mods), _json_script("ap-assets", assets), _json_script("ap-data", data or {}), _BOOT])

"""Foxglove's own MCAP reader, ``@mcap/core`` (the TypeScript library Foxglove's app opens
files with), run on Node for the tests that check a log opens there as well as in the
Python ``mcap`` library.

The packages are installed at pinned versions into ``HCLT_MCAP_CORE_DIR`` (default
``.node-mcap`` in the repository): ``@mcap/core`` reads, ``@mcap/nodejs`` gives it a file,
``@mcap/support`` decompresses zstd chunks. ``.ci/run`` installs them before the tests;
a test installs them on first use when they are missing. Node itself comes from the
machine (``node`` and ``npm`` on the PATH).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
PINS = ("@mcap/core@2.2.2", "@mcap/nodejs@1.0.2", "@mcap/support@1.1.0")
READER = r"""
const fs = require("fs");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const { FileHandleReadable } = require("@mcap/nodejs");
const { loadDecompressHandlers } = require("@mcap/support");

// Every message of the file, in the file's order for the streaming reader, as
// {topic, schema, logTime, json}: the message parsed as JSON, as Foxglove parses it.
async function main(path, mode) {
  const decompressHandlers = await loadDecompressHandlers();
  const schemas = new Map(), channels = new Map(), messages = [];
  let chunks = null, complete = true;
  const take = (channelId, logTime, data) => {
    const channel = channels.get(channelId);
    messages.push({ topic: channel.topic, schema: schemas.get(channel.schemaId).name,
                    encoding: channel.messageEncoding, logTime: logTime.toString(),
                    json: JSON.parse(new TextDecoder().decode(data)) });
  };
  if (mode === "indexed") {
    const handle = await fs.promises.open(path, "r");
    const reader = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(handle),
                                                        decompressHandlers });
    for (const [id, s] of reader.schemasById) schemas.set(id, s);
    for (const [id, c] of reader.channelsById) channels.set(id, c);
    chunks = reader.chunkIndexes.length;
    for await (const m of reader.readMessages()) take(m.channelId, m.logTime, m.data);
    await handle.close();
  } else {
    const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
    reader.append(fs.readFileSync(path));
    for (let record; (record = reader.nextRecord()); ) {
      if (record.type === "Schema") schemas.set(record.id, record);
      else if (record.type === "Channel") channels.set(record.id, record);
      else if (record.type === "Message") take(record.channelId, record.logTime, record.data);
    }
    complete = reader.done();
  }
  process.stdout.write(JSON.stringify({ chunks, complete, messages }));
}
main(process.argv[2], process.argv[3]).catch((err) => { console.error(String(err)); process.exit(1); });
"""


def mcap_core_dir() -> Path:
    """The folder with the pinned packages, installed if missing."""
    folder = Path(os.environ.get("HCLT_MCAP_CORE_DIR", REPO / ".node-mcap"))
    if not all((folder / "node_modules" / pin.rsplit("@", 1)[0] / "package.json").is_file() for pin in PINS):
        npm = shutil.which("npm")
        assert npm is not None, "the @mcap/core check needs Node.js and npm on the PATH"
        folder.mkdir(parents=True, exist_ok=True)
        subprocess.run([npm, "install", "--prefix", str(folder), "--no-audit", "--no-fund", "--no-save",
                        "--loglevel=error", *PINS], check=True)
    return folder


def read_with_mcap_core(path: Path, *, streaming: bool = False) -> dict[str, Any]:
    """Read ``path`` with ``@mcap/core``: ``McapIndexedReader`` (summary and chunk index
    first, as Foxglove opens a finished file) or, with ``streaming``, ``McapStreamReader``
    (record by record, CRCs checked, as for a file cut short). Returns ``chunks`` (indexed
    only), ``complete`` (the stream reached the footer) and ``messages``: every message as
    ``{topic, schema, encoding, logTime, json}``."""
    folder = mcap_core_dir()
    script = folder / "read_mcap.js"
    if not script.is_file() or script.read_text() != READER:
        script.write_text(READER)
    node = shutil.which("node")
    assert node is not None, "the @mcap/core check needs Node.js on the PATH"
    result = subprocess.run([node, str(script), str(path), "stream" if streaming else "indexed"],
                            capture_output=True, text=True, timeout=120)  # finds the packages beside it
    assert result.returncode == 0, f"@mcap/core could not read {path}: {result.stderr.strip()}"
    return json.loads(result.stdout)

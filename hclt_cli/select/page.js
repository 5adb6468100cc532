// The selection page of `hclt track --select`: draw one box per target on the frame,
// start the run, then follow its state until it ends. Pointer events cover mouse, pen
// and touch alike. Boxes are kept in the frame's own pixels, whatever size the canvas
// is shown at.
"use strict";

// Each target's colour (RGB), as the annotated video draws it (hclt_cli/io/draw.py, BGR there).
const COLOURS = [[0, 160, 255], [255, 200, 0], [200, 0, 255], [80, 220, 80], [255, 90, 0], [0, 200, 200],
                 [255, 80, 160], [255, 255, 255]];
const MIN_SIDE = 2;  // a drag smaller than this (frame pixels) is a click, not a box
const POLL_MS = 500;

const canvas = document.getElementById("frame");
const ctx = canvas.getContext("2d");
const image = new Image();
const boxes = [];
let drag = null;
let page = null;
let version = 0;
let phase = "selecting";
let live = false;
let shownFrame = null;
let loadingLive = false;

function colour(i, alpha = 1) {
  const [r, g, b] = COLOURS[i % COLOURS.length];
  return `rgba(${r}, ${g}, ${b}, ${alpha})`;
}

function point(event) {
  const rect = canvas.getBoundingClientRect();
  const x = (event.clientX - rect.left) * canvas.width / rect.width;
  const y = (event.clientY - rect.top) * canvas.height / rect.height;
  return [Math.min(Math.max(x, 0), canvas.width), Math.min(Math.max(y, 0), canvas.height)];
}

function boxOf(a, b) {
  return [Math.min(a[0], b[0]), Math.min(a[1], b[1]), Math.abs(a[0] - b[0]), Math.abs(a[1] - b[1])];
}

function draw() {
  ctx.drawImage(image, 0, 0, canvas.width, canvas.height);
  const width = Math.max(2, canvas.width / 320);
  ctx.font = `${Math.max(12, Math.round(canvas.width / 50))}px sans-serif`;
  for (const [i, [x, y, w, h]] of boxes.entries()) {
    ctx.lineWidth = width;
    ctx.strokeStyle = colour(i);
    ctx.strokeRect(x, y, w, h);
    ctx.fillStyle = colour(i);
    ctx.fillText(String(i + 1), x + 3, Math.max(y - 4, 14));
  }
  if (drag && drag.end) {
    const [x, y, w, h] = boxOf(drag.start, drag.end);
    ctx.setLineDash([6, 4]);
    ctx.lineWidth = width;
    ctx.strokeStyle = colour(boxes.length);
    ctx.strokeRect(x, y, w, h);
    ctx.setLineDash([]);
  }
}

function say(text) {
  document.getElementById("message").textContent = text || "";
}

function listBoxes() {
  const list = document.getElementById("boxes");
  list.replaceChildren(...boxes.map((box, i) => {
    const item = document.createElement("li");
    const swatch = document.createElement("span");
    swatch.className = "swatch";
    swatch.style.background = colour(i);
    item.append(swatch, box.map(v => Math.round(v)).join(", "));
    return item;
  }));
  const selecting = phase === "selecting";
  document.getElementById("start").disabled = !selecting || boxes.length === 0;
  document.getElementById("undo").disabled = !selecting || boxes.length === 0;
  document.getElementById("clear").disabled = !selecting || boxes.length === 0;
}

function loadFrame(info) {
  version = info.version;
  live = info.live;
  document.getElementById("newer").hidden = !live || phase !== "selecting";
  image.onload = () => {
    canvas.width = info.width;
    canvas.height = info.height;
    draw();
  };
  image.src = `frame.jpg?v=${info.version}`;
}

async function post(path, body) {
  const response = await fetch(path, {method: "POST", headers: {"Content-Type": "application/json"},
                                      body: JSON.stringify(body || {})});
  return [response.ok, await response.json()];
}

canvas.addEventListener("pointerdown", event => {
  if (phase !== "selecting" || !image.complete) return;
  canvas.setPointerCapture(event.pointerId);
  drag = {start: point(event), end: null};
  event.preventDefault();
});
canvas.addEventListener("pointermove", event => {
  if (!drag) return;
  drag.end = point(event);
  draw();
  event.preventDefault();
});
function endDrag(event) {
  if (!drag) return;
  const end = point(event);
  const box = boxOf(drag.start, end);
  drag = null;
  if (box[2] >= MIN_SIDE && box[3] >= MIN_SIDE) {
    boxes.push(box);
    say("");
  }
  draw();
  listBoxes();
}
canvas.addEventListener("pointerup", endDrag);
canvas.addEventListener("pointercancel", () => { drag = null; draw(); });

document.getElementById("undo").addEventListener("click", () => { boxes.pop(); draw(); listBoxes(); });
document.getElementById("clear").addEventListener("click", () => { boxes.length = 0; draw(); listBoxes(); });
document.getElementById("newer").addEventListener("click", async () => {
  const [, info] = await post("newer");
  boxes.length = 0;
  listBoxes();
  loadFrame(info);
});
document.getElementById("start").addEventListener("click", async () => {
  const [ok, answer] = await post("start", {boxes: boxes, version: version});
  if (!ok) {
    say(answer.error);
    return;
  }
  say("");
  phase = "starting";
  listBoxes();
  document.getElementById("newer").hidden = true;
});

function showStatus(status) {
  phase = status.phase;
  const section = document.getElementById("status");
  section.dataset.phase = phase;
  const text = {selecting: "Waiting for a selection.", starting: "Starting…", running: "Tracking.",
                ended: `Run ended: ${status.end_reason}.`}[phase] || phase;
  document.getElementById("phase").textContent = text;
  if (phase !== "selecting") {
    document.getElementById("hint").textContent = "The run, as hclt tracks it: each target in its colour.";
    document.getElementById("controls").hidden = true;
    document.getElementById("boxes").hidden = true;
  }
  if (status.frames !== undefined) {
    const fps = status.fps === null || status.fps === undefined ? "-" : status.fps.toFixed(1);
    document.getElementById("progress").textContent = `frame ${status.frames}, ${fps} FPS`;
  }
  if (status.targets) {
    const rows = status.targets.map(t => {
      const row = document.createElement("tr");
      const q = t.q_t === null ? "-" : t.q_t.toFixed(2);
      const cells = [`${t.target}`, t.state, t.detector, `Q ${q}`];
      for (const [i, value] of cells.entries()) {
        const cell = document.createElement("td");
        if (i === 0) {
          const swatch = document.createElement("span");
          swatch.className = "swatch";
          swatch.style.background = colour(t.target - 1);
          cell.append(swatch);
        }
        cell.append(value);
        row.append(cell);
      }
      return row;
    });
    document.querySelector("#targets tbody").replaceChildren(...rows);
  }
  if ((phase === "running" || phase === "ended") && status.frames !== shownFrame && !loadingLive) {
    // the server draws the targets on the frame they were tracked on
    shownFrame = status.frames;
    loadingLive = true;
    image.onload = () => { loadingLive = false; ctx.drawImage(image, 0, 0, canvas.width, canvas.height); };
    image.onerror = () => { loadingLive = false; };
    image.src = `live.jpg?f=${status.frames}`;
  }
  listBoxes();
}

async function poll() {
  try {
    const response = await fetch("status");
    showStatus(await response.json());
  } catch (error) {
    if (phase === "ended") return;  // the command has finished and stopped serving
    say("hclt is no longer answering.");
    return;
  }
  if (phase !== "ended") setTimeout(poll, POLL_MS);
}

window.addEventListener("pagehide", () => {
  if (page) navigator.sendBeacon("closed", JSON.stringify({page: page}));
});

(async () => {
  const [, info] = await post("session");
  page = info.page;
  loadFrame(info);
  poll();
})();

// fsurf view's page: the editor, the image, the sliders, and one WebSocket to the server.
//
// The page holds the scene as the user has it: the script, the orbit camera (null: the
// script's own) and the parameter values the sliders set. Any change sends a preview
// request at once (the server renders the newest one when its worker is free, so a drag
// streams frames as fast as they render) and, once input has rested for REST_MS, a
// full-size one. The address's fragment carries the same state, so a bookmark or a
// pasted link restores the view. Nothing typed goes anywhere but the server's parser.
"use strict";

(() => {
  const REST_MS = 150; // input at rest this long: the full-size image follows
  const TYPING_MS = 250; // the script is sent once typing pauses this long
  const ADDRESS_MS = 250; // the address is rewritten at most this often (browsers throttle it)
  const DEGREES_PER_WIDTH = 180; // a drag across the whole image turns the camera half a turn
  const WHEEL_ZOOM = 0.0015; // distance ×= exp(deltaY · this)
  const ORBIT_KEYS = ["theta", "phi", "distance", "fov"];

  const $ = (id) => document.getElementById(id);
  const editor = $("script");
  const backdrop = $("backdrop");
  const errorBox = $("error");
  const image = $("image");
  const canvas = image.getContext("2d");
  const stage = $("stage");
  const slidersBox = $("sliders");
  const statusLine = $("status");
  const meshFormat = $("mesh-format");
  const token = new URLSearchParams(location.search).get("token") || "";
  const highlighter = FsurfHighlight.make(JSON.parse($("words").textContent));

  const state = {
    script: null, // the text the last request carried
    camera: null, // {theta, phi, distance, look_at, fov} once the user moved it; null: the script's camera
    params: {}, // name → value the user set
    info: null, // the scene the server last described: parameters, camera, size
    nextId: 1,
    lastRenderId: 0,
    shownId: 0, // the newest image on screen
    errorId: 0,
    error: null,
    name: "scene",
    sent: {}, // id → {quality, inputAt, sentAt}
  };
  const log = []; // one entry per image shown: what the benchmark reads
  const saves = new Set(); // ids of the save requests not yet answered
  let socket = null;
  let restTimer = null;
  let fullWanted = false; // input has rested: the full image follows the newest preview
  let typingTimer = null;
  let addressTimer = null;
  let drag = null;
  let shownPng = null; // the bytes on screen, for tests: the page's CSP lets nothing fetch a blob

  // --- the address ------------------------------------------------------------------

  function fragment() {
    const p = new URLSearchParams();
    p.set("script", state.script ?? "");
    if (state.camera) {
      for (const key of ORBIT_KEYS) p.set(key, String(state.camera[key]));
      p.set("look_at", state.camera.look_at.map(String).join(","));
    }
    const names = Object.keys(state.params);
    if (names.length) p.set("params", names.map((n) => `${n}:${state.params[n]}`).join(","));
    return p.toString();
  }

  function readFragment() {
    const p = new URLSearchParams(location.hash.slice(1));
    const out = { script: p.has("script") ? p.get("script") : null, camera: null, params: {} };
    const numbers = ORBIT_KEYS.map((k) => Number(p.get(k)));
    const lookAt = (p.get("look_at") || "").split(",").map(Number);
    if (ORBIT_KEYS.every((k) => p.has(k)) && numbers.every(Number.isFinite) && lookAt.length === 3 && lookAt.every(Number.isFinite)) {
      out.camera = Object.fromEntries(ORBIT_KEYS.map((k, i) => [k, numbers[i]]));
      out.camera.look_at = lookAt;
    }
    for (const item of (p.get("params") || "").split(",")) {
      const [name, value] = item.split(":");
      if (name && /^[A-Za-z_][A-Za-z0-9_]*$/.test(name) && Number.isFinite(Number(value))) out.params[name] = Number(value);
    }
    return out;
  }

  function updateAddress() {
    if (addressTimer) return;
    addressTimer = setTimeout(() => {
      addressTimer = null;
      history.replaceState(null, "", location.pathname + location.search + "#" + fragment());
    }, ADDRESS_MS);
  }

  // --- talking to the server -------------------------------------------------------------

  function connect() {
    socket = new WebSocket(`ws://${location.host}/socket?token=${encodeURIComponent(token)}`);
    socket.binaryType = "arraybuffer";
    socket.onmessage = (event) => (typeof event.data === "string" ? onText(JSON.parse(event.data)) : onBinary(event.data));
    socket.onclose = () => {
      setStatus("the server has gone: start fsurf view again, then reload this page", "bad");
      document.body.classList.add("offline");
    };
  }

  function send(message) {
    if (socket && socket.readyState === WebSocket.OPEN) socket.send(JSON.stringify(message));
  }

  function sceneRequest(type, extra) {
    return Object.assign(
      { type, id: state.nextId++, script: state.script, camera: state.camera, params: { ...state.params } },
      extra,
    );
  }

  function requestRender(quality, inputAt) {
    if (state.script === null) return;
    const message = sceneRequest("render", { quality });
    state.lastRenderId = message.id;
    state.sent[message.id] = { quality, inputAt: inputAt ?? performance.now(), sentAt: performance.now() };
    send(message);
    document.body.classList.add("busy");
  }

  // Something the image depends on changed: a preview now, the full image once input rests.
  function changed(inputAt) {
    requestRender("preview", inputAt);
    fullWanted = false;
    clearTimeout(restTimer);
    restTimer = setTimeout(() => {
      restTimer = null;
      fullWanted = true;
      fullWhenShown();
    }, REST_MS);
    updateAddress();
  }

  // The full image is asked for once input rests and the newest preview is on screen (or answered otherwise):
  // asked sooner, its render takes both cores while the page decodes and draws that preview.
  function fullWhenShown() {
    if (!fullWanted || state.sent[state.lastRenderId]) return;
    fullWanted = false;
    requestRender("full");
  }

  function onText(message) {
    if (message.type === "hello") return onHello(message);
    if (message.type === "scene") return onScene(message);
    if (message.type === "error") return onError(message);
    if (message.type === "picked") return onPicked(message);
    if (message.type === "cancelled") return onCancelled(message);
  }

  function onHello(hello) {
    state.name = hello.name || "scene";
    $("save-mesh").hidden = meshFormat.hidden = !hello.mesh_formats.length;
    meshFormat.replaceChildren(...hello.mesh_formats.map((f) => new Option(f.slice(1).toUpperCase(), f)));
    if (state.script === null) {
      const restored = readFragment();
      state.script = restored.script ?? hello.script;
      state.camera = restored.camera;
      state.params = restored.params;
      editor.value = state.script;
      paintEditor();
    }
    changed();
  }

  function onScene(message) {
    const before = state.info;
    if (before && JSON.stringify(before.camera) !== JSON.stringify(message.camera)) state.camera = null; // the script moved it
    for (const p of message.parameters) {
      const old = before && before.parameters.find((q) => q.name === p.name);
      if (old && old.value !== p.value) delete state.params[p.name]; // the script set a new value: it wins
    }
    state.info = message;
    layoutImage();
    buildSliders();
    updateAddress();
  }

  function onError(message) {
    if (message.id === null || message.id === undefined || saves.delete(message.id)) {
      return setStatus(message.message, "bad");
    }
    if (message.id < state.shownId || message.id < state.errorId) return;
    state.errorId = message.id;
    state.error = message;
    errorBox.textContent = message.text || message.message;
    errorBox.hidden = false;
    image.classList.add("stale");
    paintEditor();
    setStatus("error", "bad");
    settle(message.id);
  }

  function onCancelled(message) {
    if (state.sent[message.id]) settle(message.id);
  }

  function settle(id) {
    delete state.sent[id];
    if (!Object.keys(state.sent).some((k) => Number(k) > id)) document.body.classList.remove("busy");
    for (const k of Object.keys(state.sent)) if (Number(k) < id) delete state.sent[k];
    fullWhenShown();
  }

  function onBinary(buffer) {
    const length = new DataView(buffer).getUint32(0);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, length)));
    const payload = new Uint8Array(buffer, 4 + length);
    if (header.type === "file") {
      saves.delete(header.id);
      return download(new Blob([payload], { type: header.mime }), header.name);
    }
    if (header.type === "image") showImage(header, payload);
  }

  // An image as something the canvas draws: a preview's raw 8-bit RGBA rows as they are (no blob, no
  // decoding), a full image's PNG decoded off the page's thread; null where it cannot be decoded.
  async function picture(header, payload) {
    if (header.encoding === "rgba") {
      const pixels = new Uint8ClampedArray(payload.buffer, payload.byteOffset, payload.byteLength);
      return new ImageData(pixels, header.width, header.height);
    }
    try {
      return await createImageBitmap(new Blob([payload], { type: "image/png" }));
    } catch {
      return null;
    }
  }

  async function showImage(header, payload) {
    const arrivedAt = performance.now();
    if (header.id <= state.shownId) return;
    const drawn = await picture(header, payload);
    if (drawn === null) return settle(header.id); // not shown; the full image may still follow
    if (header.id <= state.shownId) return drawn.close?.(); // a newer one got there first
    const decodedAt = performance.now();
    if (image.width !== header.width || image.height !== header.height) {
      image.width = header.width; // (setting either clears the canvas, so only when it changes)
      image.height = header.height;
    }
    if (drawn instanceof ImageData) {
      canvas.putImageData(drawn, 0, 0);
    } else {
      canvas.clearRect(0, 0, header.width, header.height);
      canvas.drawImage(drawn, 0, 0);
      drawn.close();
    }
    state.shownId = header.id;
    state.shown = header;
    shownPng = header.encoding === "rgba" ? null : payload;
    image.dataset.id = header.id;
    image.dataset.quality = header.quality;
    const sent = state.sent[header.id] || {};
    const shownAt = performance.now();
    const entry = { ...header, inputAt: sent.inputAt, sentAt: sent.sentAt, arrivedAt, decodedAt, shownAt };
    log.push(entry);
    requestAnimationFrame(() => (entry.paintedAt = performance.now())); // the frame that draws it begins
    if (header.id > state.errorId && state.error !== null) {
      // an error is shown and this newer image clears it (otherwise the editor is left as it is: repainting
      // its highlighted copy at every preview frame was layout work for nothing)
      state.error = null;
      errorBox.hidden = true;
      image.classList.remove("stale");
      paintEditor();
    }
    settle(header.id);
    const wait = sent.inputAt !== undefined ? ` (${Math.round(shownAt - sent.inputAt)} ms after the input)` : "";
    setStatus(`${header.quality} ${header.width}×${header.height}: rendered in ${Math.round(header.render_ms)} ms${wait}; ${header.solver}`);
  }

  // The image is shown at the script's size, or smaller to fit, never larger: previews are stretched to it.
  function layoutImage() {
    if (!state.info) return;
    const [w, h] = state.info.size;
    const scale = Math.min(1, stage.clientWidth / w, stage.clientHeight / h);
    image.style.width = `${w * scale}px`;
    image.style.height = `${h * scale}px`;
  }
  window.addEventListener("resize", layoutImage);

  // --- the editor -------------------------------------------------------------------

  function errorSpan(text, error) {
    if (!error || !error.line) return null;
    const lines = text.split("\n");
    if (error.line > lines.length) return null;
    let start = 0;
    for (let i = 0; i < error.line - 1; i++) start += lines[i].length + 1;
    start += Math.max(0, (error.column || 1) - 1);
    const rest = text.slice(start).match(/^[A-Za-z0-9_.]+|^[^\n]/);
    return [start, start + (rest ? rest[0].length : 1)];
  }

  function paintEditor() {
    const text = editor.value;
    const bad = state.error ? errorSpan(text, state.error) : null;
    backdrop.innerHTML = highlighter.html(text, bad) + "\n"; // a last empty line still has height
    backdrop.scrollTop = editor.scrollTop;
    backdrop.scrollLeft = editor.scrollLeft;
  }

  editor.addEventListener("input", () => {
    paintEditor();
    clearTimeout(typingTimer);
    typingTimer = setTimeout(() => {
      typingTimer = null;
      if (editor.value === state.script) return;
      state.script = editor.value;
      changed();
    }, TYPING_MS);
  });
  editor.addEventListener("scroll", () => {
    backdrop.scrollTop = editor.scrollTop;
    backdrop.scrollLeft = editor.scrollLeft;
  });

  // --- sliders ---------------------------------------------------------------------

  function buildSliders() {
    const rows = state.info.parameters.map((p) => {
      const value = p.name in state.params ? state.params[p.name] : p.value;
      const row = document.createElement("div");
      row.className = "slider" + (p.used ? "" : " unused");
      row.title = p.used ? "" : `the equation does not use ${p.name}`;
      const label = document.createElement("label");
      label.textContent = p.name;
      const range = document.createElement("input");
      range.type = "range";
      range.dataset.name = p.name;
      const span = p.hi - p.lo;
      range.min = String(Math.min(p.lo, value));
      range.max = String(Math.max(p.hi, value));
      range.step = String(span > 0 ? span / 1000 : "any");
      range.value = String(value);
      label.htmlFor = range.id = `slider-${p.name}`;
      const box = document.createElement("input");
      box.type = "number";
      box.step = "any";
      box.value = String(value);
      box.dataset.name = p.name;
      range.addEventListener("input", (event) => {
        state.params[p.name] = Number(range.value);
        box.value = range.value;
        changed(event.timeStamp);
      });
      box.addEventListener("change", (event) => {
        const v = Number(box.value);
        if (!Number.isFinite(v)) return;
        state.params[p.name] = v;
        range.min = String(Math.min(Number(range.min), v));
        range.max = String(Math.max(Number(range.max), v));
        range.value = String(v);
        changed(event.timeStamp);
      });
      row.append(label, range, box);
      return row;
    });
    slidersBox.replaceChildren(...rows);
    slidersBox.hidden = !rows.length;
  }

  // --- the camera -------------------------------------------------------------------

  // The camera as shown: the user's, else the script's (as an orbit)
  function shownCamera() {
    const c = state.camera || (state.info ? state.info.camera : { theta: 30, phi: -20, distance: 20, look_at: [0, 0, 0], fov: 40 });
    return { theta: c.theta, phi: c.phi, distance: c.distance, look_at: [...c.look_at], fov: c.fov };
  }

  // The user's camera, made from the shown one when first moved
  function camera() {
    if (!state.camera) state.camera = shownCamera();
    return state.camera;
  }

  function place(event) {
    const r = image.getBoundingClientRect();
    return { u: (event.clientX - r.left) / r.width, v: (event.clientY - r.top) / r.height, width: r.width };
  }

  image.addEventListener("pointerdown", (event) => {
    if (event.button !== 0) return;
    event.preventDefault();
    image.setPointerCapture(event.pointerId);
    const c = shownCamera();
    drag = { x: event.clientX, y: event.clientY, theta: c.theta, phi: c.phi, width: place(event).width };
  });
  image.addEventListener("pointermove", (event) => {
    if (!drag) return;
    const k = DEGREES_PER_WIDTH / drag.width;
    const theta = drag.theta - (event.clientX - drag.x) * k;
    const phi = Math.max(-90, Math.min(90, drag.phi - (event.clientY - drag.y) * k));
    const shown = shownCamera();
    if (theta === shown.theta && phi === shown.phi) return;
    const c = camera();
    c.theta = theta;
    c.phi = phi;
    changed(event.timeStamp);
  });
  const endDrag = () => (drag = null);
  image.addEventListener("pointerup", endDrag);
  image.addEventListener("pointercancel", endDrag);
  image.addEventListener("lostpointercapture", endDrag);
  image.addEventListener("dragstart", (event) => event.preventDefault());

  stage.addEventListener(
    "wheel",
    (event) => {
      event.preventDefault();
      const c = camera();
      const step = event.deltaMode === 1 ? 40 : event.deltaMode === 2 ? 800 : 1; // lines, pages → pixels
      c.distance *= Math.exp(event.deltaY * step * WHEEL_ZOOM);
      changed(event.timeStamp);
    },
    { passive: false },
  );

  image.addEventListener("dblclick", (event) => {
    if (!state.shownId) return;
    const { u, v } = place(event);
    send({ type: "pick", id: state.shownId, u: Math.min(1, Math.max(0, u)), v: Math.min(1, Math.max(0, v)) });
  });

  function onPicked(message) {
    if (!message.hit) return setStatus(message.message || "nothing of the surface there to centre on");
    const c = camera();
    c.look_at = message.position;
    c.distance = message.depth; // the eye stays as far from the new centre as it was from that point
    changed();
  }

  // --- saving ---------------------------------------------------------------------

  function download(blob, name) {
    const a = document.createElement("a");
    a.href = URL.createObjectURL(blob);
    a.download = name;
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(a.href), 10000);
    setStatus(`saved ${name}`);
  }

  function save(format) {
    const message = sceneRequest("save", { format });
    saves.add(message.id);
    send(message);
    setStatus(`rendering ${format.replace(".", "").toUpperCase()} to save…`);
  }

  $("save-png").addEventListener("click", () => save("png"));
  $("save-exr").addEventListener("click", () => save("exr"));
  $("save-mesh").addEventListener("click", () => save(meshFormat.value));
  $("save-script").addEventListener("click", () =>
    download(new Blob([editor.value], { type: "text/plain" }), `${state.name}.fsurf`),
  );
  $("reset-camera").addEventListener("click", () => {
    state.camera = null;
    changed();
  });

  function setStatus(text, kind) {
    statusLine.textContent = text;
    statusLine.className = kind || "";
  }

  // for tests and the benchmark: the state as the page has it, and what it showed when
  // settled: nothing waits to be sent, and the newest request's full image (or error) is shown
  const settled = () =>
    !typingTimer &&
    !restTimer &&
    !fullWanted &&
    !addressTimer &&
    state.lastRenderId > 0 &&
    ((state.shownId === state.lastRenderId && state.shown.quality === "full") || state.errorId === state.lastRenderId);
  const png = () => (shownPng ? btoa(Array.from(shownPng, (b) => String.fromCharCode(b)).join("")) : null);
  window.fsurfView = { state, log, fragment, highlighter, settled, png };
  connect();
})();

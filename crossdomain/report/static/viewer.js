// The crossdomain run report: tables from the embedded run data and a three.js point viewer.
// Reads the JSON in #crossdomain-data (written by crossdomain.report); needs window.THREE.
(function () {
  "use strict";
  const data = JSON.parse(document.getElementById("crossdomain-data").textContent);
  const classes = data.classes;
  const UNLABELLED = [200, 200, 200];   // light grey: distinct from the dark-grey background class
  const NO_DATA = [235, 235, 235];

  function decode(b64, Type) {
    const bin = atob(b64);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Type(bytes.buffer);
  }
  const TYPES = { float32: Float32Array, int16: Int16Array, uint8: Uint8Array, int32: Int32Array };
  function el(tag, attrs, text) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
    if (text !== undefined) e.textContent = text;
    return e;
  }
  const fmt = (x, d = 3) => (x === null || x === undefined || Number.isNaN(x)) ? "–" : Number(x).toFixed(d);
  const int = (x) => Number(x).toLocaleString("en-US");
  const rgb = (c) => `rgb(${c[0]},${c[1]},${c[2]})`;

  // ---------- header, inputs, timings, config, pictures ----------
  const run = data.run;
  const settings = run.settings || {};
  document.getElementById("run-meta").textContent =
    `crossdomain ${run.version} · ${run.command} · ${run.created} · cloud ${run.cloud} · ${int(data.points.total)} points · ${data.views.length} views` +
    (settings.segmenter ? ` · segmenter ${settings.segmenter}` : "") + (settings.visibility ? ` · visibility ${settings.visibility}` : "");
  document.getElementById("sampling").textContent =
    `Viewer shows ${data.points.sampling}. Coordinates relative to the centre (${data.points.centre.map((c) => c.toFixed(3)).join(", ")}).` +
    (run.notes && run.notes.length ? " " + run.notes.join(" ") : "");

  function table(caption, head, rows, opts = {}) {
    const t = el("table", opts.id ? { id: opts.id } : {});
    if (caption) t.appendChild(el("caption", {}, caption));
    const tr = el("tr");
    head.forEach((h, i) => tr.appendChild(el("th", i === 0 ? { class: "name" } : {}, h)));
    t.appendChild(tr);
    for (const r of rows) {
      const row = el("tr");
      r.forEach((c, i) => {
        const td = el("td", i === 0 ? { class: "name" } : {});
        if (c && typeof c === "object" && c.text !== undefined) { td.textContent = c.text; if (c.bg) td.style.background = c.bg; }
        else td.textContent = c;
        row.appendChild(td);
      });
      t.appendChild(row);
    }
    return t;
  }

  const show = (v) => v === null || v === undefined ? "–" : Array.isArray(v) ? v.map(show).join(", ")
    : typeof v === "object" ? Object.entries(v).map(([a, b]) => `${a} → ${show(b)}`).join(", ") : String(v);
  const settingRows = Object.entries(settings);
  if (settingRows.length) document.getElementById("inputs").appendChild(table("Run settings", ["setting", "value"],
    settingRows.map(([k, v]) => [k, show(v)]), { id: "settings-table" }));
  const inputs = run.inputs || [];
  document.getElementById("inputs").appendChild(table(
    "Inputs (paths relative to the run folder, where this report and its run.json are)", ["file", "role", "points", "views", "CRS"],
    inputs.map((i) => [i.path, i.role || "–", i.points != null ? int(i.points) : "–", i.views != null ? int(i.views) : "–",
      i.crs || "–"]), { id: "inputs-table" }));
  const timings = Object.entries(data.timings_s || {});
  if (timings.length) {
    const total = timings.reduce((s, [, v]) => s + v, 0);
    document.getElementById("timings").appendChild(table("Time per stage", ["stage", "seconds"],
      [...timings.map(([k, v]) => [k, fmt(v, 2)]), ["total", fmt(total, 2)]]));
  }
  for (const t of data.tables || []) {
    document.getElementById("tables-section").hidden = false;
    document.getElementById("tables").appendChild(table(t.title, t.columns,
      t.rows.map((r) => r.map((c) => (c === null || c === undefined) ? "–" : typeof c === "number" ? (Number.isInteger(c) ? int(c) : fmt(c)) : String(c)))));
  }
  if (data.config) document.getElementById("config").textContent = data.config;
  else document.getElementById("config-section").hidden = true;   // the run settings say what ran
  if (data.views.some((v) => v.report)) {
    document.getElementById("tables-section").hidden = false;
    document.getElementById("tables").appendChild(table(`Views (${data.views.length}): what the run printed for each`,
      ["view", "points seen and labelled; visibility"], data.views.map((v) => [v.name, v.report || "–"]), { id: "views-table" }));
  }
  const pics = document.getElementById("pictures");
  document.getElementById("pictures-section").hidden = !data.pictures.length;
  for (const p of data.pictures) {
    const f = el("figure");
    f.appendChild(el("figcaption", {}, `${p.title} (${p.file})`));
    const img = el("img", { alt: p.title, title: p.file });
    img.src = p.uri;
    f.appendChild(img);
    pics.appendChild(f);
  }

  // ---------- scores, counts, confusion ----------
  const stages = Object.entries(data.stages || {});
  const metricsDiv = document.getElementById("metrics");
  if (!stages.length) {
    metricsDiv.textContent = "No scores: the run had no ground truth (--truth-field).";
    document.getElementById("confusion-section").hidden = true;
  }
  else {
    const names = classes.names;
    const meanOver = stages[0][1].mean_over || null;
    metricsDiv.appendChild(table("IoU per class and means",
      ["stage", ...names.map((n) => `IoU ${n}`), "mean precision", "mean recall", "OA", "mIoU", "coverage"],
      stages.map(([s, m]) => [s, ...names.map((n) => fmt(m.per_class[n] ? m.per_class[n].iou : null)),
        fmt(m.mean ? m.mean.precision : null), fmt(m.mean ? m.mean.recall : null), fmt(m.oa), fmt(m.miou), fmt(m.coverage)]),
      { id: "scores-table" }));
    if (meanOver) metricsDiv.appendChild(el("p", { class: "note" }, `Means over: ${meanOver.join(", ")}.`));
    const conf = document.getElementById("confusion");
    document.getElementById("confusion-section").hidden = !stages.some(([, m]) => m.confusion);
    for (const [s, m] of stages) {
      if (!m.confusion) continue;
      const cm = m.confusion;
      const rows = cm.map((r, i) => {
        const tot = r.reduce((a, b) => a + b, 0) || 1;
        return [names[i], ...r.map((v, j) => {
          const share = v / tot;
          const hue = i === j ? "120" : "0";
          return { text: int(v), bg: `hsla(${hue}, 60%, 50%, ${(0.08 + 0.6 * share).toFixed(2)})` };
        })];
      });
      conf.appendChild(table(`${s}: true class (rows) vs predicted (columns); shade = share of the row`,
        ["true \\ predicted", ...names, "unlabelled"], rows));
    }
  }
  const counts = Object.entries(data.counts || {});
  if (counts.length) {
    document.getElementById("counts").appendChild(table("Points per class at each stage (whole cloud)",
      ["class", ...counts.map(([s]) => s)],
      [...classes.names, "unlabelled"].map((n, i) => [n, ...counts.map(([, c]) => c[i])])
        .filter((r, i) => i === classes.names.length || r.slice(1).some((v) => v > 0)).map((r) => [r[0], ...r.slice(1).map(int)]),
      { id: "counts-table" }));
  } else document.getElementById("counts").textContent = "(no per-stage labels in the cloud)";

  // ---------- the 3D viewer ----------
  const THREE = window.THREE;
  const P = data.points;
  const positions = decode(P.positions, Float32Array);
  const n = positions.length / 3;
  const attrs = {};
  for (const [k, a] of Object.entries(P.attributes)) attrs[k] = decode(a.data, TYPES[a.dtype]);

  const modes = [];
  if (attrs.labels) modes.push(["labels", "class (final labels)"]);
  if (attrs.truth) modes.push(["truth", "ground truth"]);
  if (attrs.labels && attrs.truth) modes.push(["error", "error vs ground truth"]);
  if (attrs.instance) modes.push(["instance", "instance (object id)"]);
  if (attrs.lane) modes.push(["lane", "lane marking"]);
  if (attrs.confidence) modes.push(["confidence", "confidence (vote share)"]);
  if (attrs.views) modes.push(["views", "views that saw the point"]);
  if (attrs.colors) modes.push(["colors", "point colour (RGB)"]);
  const select = document.getElementById("color-mode");
  for (const [v, t] of modes) select.appendChild(el("option", { value: v }, t));

  // (no spread: Math.max(...array) overflows the call stack beyond ~100k points)
  const maxViews = attrs.views ? attrs.views.reduce((m, v) => (v > m ? v : m), 1) : 1;
  function ramp(t) {  // viridis, five stops
    const s = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
    const x = Math.min(Math.max(t, 0), 1) * (s.length - 1), i = Math.min(Math.floor(x), s.length - 2), f = x - i;
    return [0, 1, 2].map((k) => s[i][k] + f * (s[i + 1][k] - s[i][k]));
  }
  const colors = new Float32Array(n * 3);
  // three.js treats vertex colours as linear and writes sRGB: convert so swatches and points match
  const LINEAR = new Float32Array(256).map((_, i) => { const x = i / 255; return x <= 0.04045 ? x / 12.92 : Math.pow((x + 0.055) / 1.055, 2.4); });
  const legend = document.getElementById("legend");
  function legendRows(rows, title) {
    legend.innerHTML = "";
    legend.appendChild(el("div", { class: "legend-title" }, title));
    for (const [c, label] of rows) {
      const d = el("div", { class: "legend-row" });
      const sw = el("span", { class: "swatch" });
      sw.style.background = rgb(c);
      d.appendChild(sw);
      d.appendChild(document.createTextNode(label));
      legend.appendChild(d);
    }
  }
  function legendRamp(title, lo, hi) {
    legend.innerHTML = "";
    legend.appendChild(el("div", { class: "legend-title" }, title));
    const r = el("div", { class: "ramp" });
    r.style.background = `linear-gradient(to right, ${[0, 0.25, 0.5, 0.75, 1].map((t) => rgb(ramp(t).map(Math.round))).join(",")})`;
    legend.appendChild(r);
    legend.appendChild(el("div", {}, `${lo} … ${hi}`));
  }
  function classColour(l) { return l < 0 ? UNLABELLED : classes.colors[l]; }
  function idColour(id) {  // a well-spread hue per id (golden angle), -1 = none
    if (id < 0) return UNLABELLED;
    const h = (id * 137.508) % 360, s = 0.65 + 0.25 * ((id * 7) % 3) / 2, v = 0.85;
    const f = (k) => { const x = (k + h / 60) % 6; return v - v * s * Math.max(0, Math.min(x, 4 - x, 1)); };
    return [f(5), f(3), f(1)].map((c) => Math.round(255 * c));
  }
  function idLegend(values, what) {
    const ids = new Set();
    for (let i = 0; i < n; i++) if (values[i] >= 0) ids.add(values[i]);
    const shown = [...ids].sort((a, b) => a - b);
    legendRows([...shown.slice(0, 12).map((id) => [idColour(id), `${what} ${id}`]),
      ...(shown.length > 12 ? [[NO_DATA, `… ${shown.length - 12} more`]] : []), [UNLABELLED, `no ${what}`]],
      `${shown.length} ${what}s among the points shown, one colour per id`);
  }
  function classLegend(values, title) {
    const C = classes.names.length, cnt = new Array(C + 1).fill(0);
    for (let i = 0; i < n; i++) cnt[values[i] < 0 ? C : values[i]]++;
    const rows = classes.names.map((nm, c) => [classes.colors[c], `${nm} (${int(cnt[c])})`, cnt[c]]);
    legendRows([...(C > 12 ? rows.filter((r) => r[2] > 0) : rows), [UNLABELLED, `unlabelled (${int(cnt[C])})`]],
      title + " — points shown per class" + (C > 12 ? " (classes present)" : ""));
  }
  function paint(mode) {
    for (let i = 0; i < n; i++) {
      let c;
      if (mode === "labels" || mode === "truth") c = classColour(attrs[mode][i]);
      else if (mode === "error") {
        const l = attrs.labels[i], t = attrs.truth[i];
        c = t < 0 ? NO_DATA : l < 0 ? UNLABELLED : l === t ? [44, 160, 44] : [214, 39, 40];
      } else if (mode === "instance" || mode === "lane") c = idColour(attrs[mode][i]);
      else if (mode === "confidence") c = ramp(attrs.confidence[i] / 255);
      else if (mode === "views") c = attrs.views[i] === 0 ? UNLABELLED : ramp(attrs.views[i] / maxViews);
      else if (mode === "colors") c = [attrs.colors[3 * i], attrs.colors[3 * i + 1], attrs.colors[3 * i + 2]];
      else c = [90, 90, 90];
      colors[3 * i] = LINEAR[c[0] | 0]; colors[3 * i + 1] = LINEAR[c[1] | 0]; colors[3 * i + 2] = LINEAR[c[2] | 0];
    }
    if (mode === "labels") classLegend(attrs.labels, "final labels");
    else if (mode === "truth") classLegend(attrs.truth, "ground truth");
    else if (mode === "error") legendRows([[[44, 160, 44], "correct"], [[214, 39, 40], "wrong class"],
      [UNLABELLED, "unlabelled"], [NO_DATA, "no ground truth"]], "labels vs ground truth");
    else if (mode === "instance") idLegend(attrs.instance, "instance");
    else if (mode === "lane") idLegend(attrs.lane, "lane");
    else if (mode === "confidence") legendRamp("winner's share of the votes", "0", "1");
    else if (mode === "views") legendRamp("views that saw the point (grey: none)", "1", String(maxViews));
    else if (mode === "colors") legendRows([], "the cloud's own colours");
    if (geometry) geometry.attributes.color.needsUpdate = true;
  }

  const canvas = document.getElementById("canvas");
  const host = document.getElementById("viewer");
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  renderer.setClearColor(0xffffff, 1);
  const scene = new THREE.Scene();
  const extent = Math.max(...P.extent, 1e-6);
  const camera = new THREE.PerspectiveCamera(50, 1, extent * 1e-3, extent * 20);
  const up = new THREE.Vector3(...data.up).normalize();   // z for surveys and lidar, -y for camera-frame clouds
  camera.up.copy(up);
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute("position", new THREE.BufferAttribute(positions, 3));
  geometry.setAttribute("color", new THREE.BufferAttribute(colors, 3));
  const material = new THREE.PointsMaterial({ size: 2, sizeAttenuation: false, vertexColors: true });
  scene.add(new THREE.Points(geometry, material));

  // Camera frusta: apex at the camera centre, image-plane corners at a depth of 6 % of the framed cloud.
  const frame = P.frame || { centre: [0, 0, 0], extent: P.extent };
  const frusta = new THREE.Group();
  const pickables = [];
  const depth = 0.06 * Math.max(Math.hypot(...frame.extent), 1e-6);
  data.views.forEach((v, i) => {
    const R = v.rotation, t = v.centre;
    const toWorld = (x, y, z) => new THREE.Vector3(
      R[0][0] * x + R[0][1] * y + R[0][2] * z + t[0],
      R[1][0] * x + R[1][1] * y + R[1][2] * z + t[1],
      R[2][0] * x + R[2][1] * y + R[2][2] * z + t[2]);
    const corner = (u, w) => toWorld((u - v.cx) / v.fx * depth, (w - v.cy) / v.fy * depth, depth);
    const apex = toWorld(0, 0, 0);
    const c = [corner(-0.5, -0.5), corner(v.width - 0.5, -0.5), corner(v.width - 0.5, v.height - 0.5), corner(-0.5, v.height - 0.5)];
    const pts = [];
    for (let k = 0; k < 4; k++) pts.push(apex, c[k], c[k], c[(k + 1) % 4]);
    const lines = new THREE.LineSegments(new THREE.BufferGeometry().setFromPoints(pts),
      new THREE.LineBasicMaterial({ color: 0x1f2933 }));
    lines.userData.view = i;
    const faces = new THREE.BufferGeometry().setFromPoints([apex, c[0], c[1], apex, c[1], c[2], apex, c[2], c[3], apex, c[3], c[0], c[0], c[1], c[2], c[0], c[2], c[3]]);
    const pick = new THREE.Mesh(faces, new THREE.MeshBasicMaterial({ color: 0x3e7cb1, transparent: true, opacity: 0.12, side: THREE.DoubleSide, depthWrite: false }));
    pick.userData.view = i;
    pick.userData.planeCentre = c.reduce((a, b) => a.clone().add(b)).multiplyScalar(0.25);
    frusta.add(lines); frusta.add(pick);
    pickables.push(pick);
  });
  scene.add(frusta);

  const controls = new THREE.OrbitControls(camera, canvas);
  // frame the cloud's bulk (2nd..98th percentiles per axis), not stray points or the camera frusta
  const target = new THREE.Vector3(...frame.centre);
  const radius = Math.max(0.5 * Math.hypot(...frame.extent), 1e-6);
  // an oblique view from above: back along the scene's horizontal axis, raised along up
  const side = Math.abs(up.z) > 0.9 ? new THREE.Vector3(-0.5, -1, 0) : new THREE.Vector3(0.35, 0, -1);
  side.sub(up.clone().multiplyScalar(side.dot(up))).normalize();
  camera.position.copy(side.multiplyScalar(1.45 * radius).add(up.clone().multiplyScalar(0.85 * radius)).add(target));
  controls.target.copy(target);
  controls.update();

  function resize() {
    const w = host.clientWidth, h = host.clientHeight;
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(h, 1);
    camera.updateProjectionMatrix();
  }
  function render() { renderer.render(scene, camera); }
  window.addEventListener("resize", () => { resize(); render(); });
  controls.addEventListener("change", render);

  let selected = -1;
  function selectView(i) {
    const v = data.views[i];
    if (!v) return false;
    pickables.forEach((p, k) => { p.material.opacity = k === i ? 0.45 : 0.12; });
    selected = i;
    const panel = document.getElementById("photo-panel");
    panel.hidden = false;
    document.getElementById("photo-title").textContent = `View ${i + 1} of ${data.views.length}: ${v.name}`;
    document.getElementById("photo-note").textContent =
      `${v.width}×${v.height} px, fx ${fmt(v.fx, 1)}, fy ${fmt(v.fy, 1)}` + (v.image ? "" : " — the run kept no copy of this photo") +
      (v.report ? ` — ${v.report}` : "");
    const img = document.getElementById("photo-image"), mask = document.getElementById("photo-mask");
    img.src = v.image || ""; img.parentElement.hidden = !v.image;
    mask.src = v.mask || ""; mask.parentElement.hidden = !v.mask;
    document.getElementById("mask-caption").textContent = `mask (${v.mask_source || "segmenter output"}), class colours as in the legend`;
    render();
    return true;
  }
  const ray = new THREE.Raycaster();
  let down = null;
  canvas.addEventListener("pointerdown", (e) => { down = [e.clientX, e.clientY]; });
  canvas.addEventListener("pointerup", (e) => {
    if (!down || Math.hypot(e.clientX - down[0], e.clientY - down[1]) > 4 || !frusta.visible) return;
    const r = canvas.getBoundingClientRect();
    ray.setFromCamera(new THREE.Vector2((e.clientX - r.left) / r.width * 2 - 1, -((e.clientY - r.top) / r.height) * 2 + 1), camera);
    const hit = ray.intersectObjects(pickables, false)[0];
    if (hit) selectView(hit.object.userData.view);
  });
  select.addEventListener("change", () => { paint(select.value); render(); });
  document.getElementById("point-size").addEventListener("input", (e) => { material.size = Number(e.target.value); render(); });
  document.getElementById("show-frusta").addEventListener("change", (e) => { frusta.visible = e.target.checked; render(); });

  resize();
  paint(modes.length ? modes[0][0] : "none");
  render();

  // For scripted checks (and users' consoles): the view names and where a frustum is on screen.
  window.crossdomainReport = {
    ready: true,
    views: data.views.map((v) => v.name),
    colorModes: modes.map((m) => m[0]),
    selectView,
    setColorMode(m) { select.value = m; paint(m); render(); },
    viewScreenPosition(i) {
      const p = pickables[i].userData.planeCentre.clone().project(camera);
      const r = canvas.getBoundingClientRect();
      return { x: r.left + (p.x + 1) / 2 * r.width, y: r.top + (1 - p.y) / 2 * r.height, visible: Math.abs(p.x) < 1 && Math.abs(p.y) < 1 && p.z < 1 };
    },
    get selected() { return selected; },
    up: data.up,
    target: frame.centre,
    // where the scene's up points on screen, in pixels from the framed centre (negative y: upwards)
    screenUp() {
      const a = target.clone().project(camera), b = target.clone().add(up.clone().multiplyScalar(0.2 * radius)).project(camera);
      const r = canvas.getBoundingClientRect();
      return { dx: (b.x - a.x) / 2 * r.width, dy: -(b.y - a.y) / 2 * r.height };
    },
  };
})();

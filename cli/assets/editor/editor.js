// fluidrec editor: top views of target particles, click-to-select, placement of the edited
// area with a live fused-height preview, and the save / apply / batch-file actions.
// Everything is computed by the server (the `editing` crate); this page draws and asks.
'use strict';
(() => {
  const $ = (id) => document.getElementById(id);

  // ---- server ---------------------------------------------------------------------------
  async function api(path, body) {
    const init = body === undefined ? {} : {
      method: 'POST',
      headers: { 'Content-Type': 'application/json' },
      body: JSON.stringify(body),
    };
    const r = await fetch(path, init);
    const type = r.headers.get('Content-Type') || '';
    if (type.startsWith('application/json')) {
      const j = await r.json();
      if (!r.ok) throw new Error(j.error || `${r.status} ${r.statusText}`);
      return j;
    }
    if (!r.ok) throw new Error(`${r.status} ${r.statusText}`);
    return r.arrayBuffer();
  }

  // Frame format: "FRF1", u32 n, f32 x[n], y[n], z[n], u32 id[n] (little-endian).
  function decodeFrame(buf) {
    const magic = String.fromCharCode(...new Uint8Array(buf, 0, 4));
    if (magic !== 'FRF1') throw new Error('not a frame');
    const n = new DataView(buf).getUint32(4, true);
    const f = {
      n,
      x: new Float32Array(buf, 8, n),
      y: new Float32Array(buf, 8 + 4 * n, n),
      z: new Float32Array(buf, 8 + 8 * n, n),
      id: new Uint32Array(buf, 8 + 12 * n, n),
    };
    let zmin = Infinity, zmax = -Infinity, maxId = 0;
    for (let k = 0; k < n; k++) {
      const z = f.z[k];
      if (z < zmin) zmin = z;
      if (z > zmax) zmax = z;
      if (f.id[k] > maxId) maxId = f.id[k];
    }
    f.zmin = zmin; f.zmax = zmax; f.maxId = maxId;
    f.index = new Int32Array(maxId + 1).fill(-1);
    for (let k = 0; k < n; k++) f.index[f.id[k]] = k;
    return f;
  }

  // ---- state ----------------------------------------------------------------------------
  const st = {
    scenes: [],
    t: 0,               // the timeline; each view shows t mod its frame count
    frames: new Map(),  // "scene/frame" -> decoded frame (a few kept)
    sel: null,          // the feature's click {scene, frame, x, y, radius}
    selIds: null,       // Uint8Array mask over ids
    selCount: 0,
    area: null,         // the edited area's click
    preview: null,      // the last preview answer
    saved: [],          // {key, index, out}
    playing: null,
    busy: 0,
  };
  const views = {
    a: { canvas: $('view-a'), select: $('scene-a'), radius: $('radius-a'), scene: 0, hover: null },
    b: { canvas: $('view-b'), select: $('scene-b'), radius: $('radius-b'), scene: 0, hover: null },
  };
  const editor = {
    ready: false, state: st, views,
    lastSelect: null, lastPreview: null, lastSave: null, lastApply: null, lastExport: null,
    errors: [],
    counts: { select: 0, preview: 0 },
  };
  window.fluidrecEditor = editor;

  function status(text, error) {
    const s = $('status');
    s.textContent = text;
    s.classList.toggle('error', !!error);
    if (error) editor.errors.push(text);
  }
  function log(text) {
    const l = $('log');
    l.textContent += `${new Date().toLocaleTimeString()}  ${text}\n`;
    l.scrollTop = l.scrollHeight;
  }
  const fmt = (v, digits = 3) => (v === null || v === undefined ? '–' : Number(v).toFixed(digits));

  // ---- geometry -------------------------------------------------------------------------
  function geometry(v) {
    const s = st.scenes[v.scene];
    const d = s.spacing;
    const [x0, y0, x1, y1] = s.bounds;
    const cols = Math.round((x1 - x0) / d) + 1, rows = Math.round((y1 - y0) / d) + 1;
    return { d, x0, y0, cols, rows, X0: x0 - d / 2, Y0: y0 - d / 2, X1: x1 + d / 2, Y1: y1 + d / 2 };
  }
  function layout(v) {
    const g = geometry(v);
    const maxW = 560, maxH = 420;
    const aspect = (g.X1 - g.X0) / (g.Y1 - g.Y0);
    let w = maxW, h = Math.round(maxW / aspect);
    if (h > maxH) { h = maxH; w = Math.round(maxH * aspect); }
    v.canvas.width = w; v.canvas.height = h;
    v.off = document.createElement('canvas');
    v.off.width = g.cols; v.off.height = g.rows;
    v.zr = null;
    const extent = Math.max(g.X1 - g.X0, g.Y1 - g.Y0);
    v.radius.max = (extent / 2).toFixed(4);
    v.radius.step = (g.d / 10).toPrecision(2);
    if (Number(v.radius.value) > extent / 2 || Number(v.radius.value) <= 0) v.radius.value = (extent / 10).toFixed(4);
    showRadius(v);
  }
  function toDomain(v, cx, cy) {
    const g = geometry(v);
    return [g.X0 + (cx / v.canvas.width) * (g.X1 - g.X0), g.Y1 - (cy / v.canvas.height) * (g.Y1 - g.Y0)];
  }
  function toCanvas(v, x, y) {
    const g = geometry(v);
    return [((x - g.X0) / (g.X1 - g.X0)) * v.canvas.width, ((g.Y1 - y) / (g.Y1 - g.Y0)) * v.canvas.height];
  }
  function lengthOnCanvas(v, r) {
    const g = geometry(v);
    return (r / (g.X1 - g.X0)) * v.canvas.width;
  }
  // Client (page) coordinates of a domain point, for tests that click it.
  editor.toClient = (side, x, y) => {
    const v = views[side];
    const rect = v.canvas.getBoundingClientRect();
    const [cx, cy] = toCanvas(v, x, y);
    return { x: rect.left + (cx * rect.width) / v.canvas.width, y: rect.top + (cy * rect.height) / v.canvas.height };
  };
  function eventDomain(v, ev) {
    const rect = v.canvas.getBoundingClientRect();
    const cx = ((ev.clientX - rect.left) * v.canvas.width) / rect.width;
    const cy = ((ev.clientY - rect.top) * v.canvas.height) / rect.height;
    return toDomain(v, cx, cy);
  }

  // ---- frames ---------------------------------------------------------------------------
  const frameOf = (v) => st.t % st.scenes[v.scene].frames;
  async function frame(scene, f) {
    const key = `${scene}/${f}`;
    let p = st.frames.get(key);
    if (!p) {
      p = api(`/api/scenes/${scene}/frames/${f}`).then(decodeFrame);
      st.frames.set(key, p);
      p.catch(() => st.frames.delete(key));
      while (st.frames.size > 12) st.frames.delete(st.frames.keys().next().value);
    }
    return p;
  }

  // ---- drawing --------------------------------------------------------------------------
  // Height colours: deep blue → cyan → white.
  const RAMP = [[16, 36, 94], [30, 96, 170], [48, 170, 214], [150, 222, 236], [250, 252, 255]];
  const LUT = new Uint8ClampedArray(256 * 3);
  for (let i = 0; i < 256; i++) {
    const t = (i / 255) * (RAMP.length - 1), k = Math.min(Math.floor(t), RAMP.length - 2), u = t - k;
    for (let c = 0; c < 3; c++) LUT[3 * i + c] = RAMP[k][c] * (1 - u) + RAMP[k + 1][c] * u;
  }

  function render(v, f, zOverride) {
    const g = geometry(v);
    if (!v.zr) v.zr = [f.zmin, f.zmax];
    v.zr = [Math.min(v.zr[0], f.zmin), Math.max(v.zr[1], f.zmax)];
    if (zOverride) {
      for (const z of zOverride.z) v.zr = [Math.min(v.zr[0], z), Math.max(v.zr[1], z)];
    }
    const [lo, hi] = v.zr;
    const span = hi - lo > 1e-9 ? hi - lo : 1;
    const ctx = v.off.getContext('2d');
    const img = ctx.createImageData(g.cols, g.rows);
    const px = img.data;
    let z = f.z;
    if (zOverride) {
      z = Float32Array.from(f.z);
      for (let i = 0; i < zOverride.ids.length; i++) {
        const k = zOverride.ids[i] <= f.maxId ? f.index[zOverride.ids[i]] : -1;
        if (k >= 0) z[k] = zOverride.z[i];
      }
    }
    const mask = v === views.a && st.sel && st.sel.scene === v.scene ? st.selIds : null;
    let highlighted = 0;
    for (let k = 0; k < f.n; k++) {
      const i = Math.round((f.x[k] - g.x0) / g.d), j = Math.round((f.y[k] - g.y0) / g.d);
      if (i < 0 || j < 0 || i >= g.cols || j >= g.rows) continue;
      const o = 4 * ((g.rows - 1 - j) * g.cols + i);
      const c = 3 * Math.max(0, Math.min(255, Math.round(((z[k] - lo) / span) * 255)));
      let r = LUT[c], gr = LUT[c + 1], b = LUT[c + 2];
      const id = f.id[k];
      if (mask && id < mask.length && mask[id]) {
        highlighted++;
        r = 0.35 * r + 0.65 * 255; gr = 0.35 * gr + 0.65 * 74; b = 0.35 * b + 0.65 * 61;
      }
      px[o] = r; px[o + 1] = gr; px[o + 2] = b; px[o + 3] = 255;
    }
    ctx.putImageData(img, 0, 0);
    v.drawn = f;
    if (v === views.a) {
      v.highlighted = highlighted;
      $('sel-count').textContent = mask ? String(highlighted) : '0';
    }
    overlay(v);
  }

  function circle(ctx, v, x, y, r, colour, dash) {
    const [cx, cy] = toCanvas(v, x, y);
    ctx.save();
    ctx.strokeStyle = colour;
    ctx.lineWidth = 1.5;
    if (dash) ctx.setLineDash([4, 4]);
    ctx.beginPath();
    ctx.arc(cx, cy, Math.max(1, lengthOnCanvas(v, r)), 0, 2 * Math.PI);
    ctx.stroke();
    ctx.restore();
  }

  function overlay(v) {
    const ctx = v.canvas.getContext('2d');
    ctx.imageSmoothingEnabled = false;
    ctx.clearRect(0, 0, v.canvas.width, v.canvas.height);
    if (v.off) ctx.drawImage(v.off, 0, 0, v.canvas.width, v.canvas.height);
    const r = Number(v.radius.value);
    if (v === views.a && st.sel && st.sel.scene === v.scene) circle(ctx, v, st.sel.x, st.sel.y, st.sel.radius, '#ff4a3d');
    if (v === views.b && st.area && st.area.scene === v.scene) circle(ctx, v, st.area.x, st.area.y, st.area.radius, '#ffd24a');
    if (v.hover) circle(ctx, v, v.hover[0], v.hover[1], r, 'rgba(255,255,255,0.6)', true);
  }

  async function draw(v) {
    const scene = v.scene, f = frameOf(v);
    const data = await frame(scene, f);
    if (scene !== v.scene || f !== frameOf(v)) return; // moved on meanwhile
    let z = null;
    const p = st.preview;
    if (v === views.b && p && st.area && p.scene === scene && p.frame === f) z = p;
    render(v, data, z);
  }

  function drawSide() {
    const c = $('side'), ctx = c.getContext('2d');
    ctx.clearRect(0, 0, c.width, c.height);
    const p = st.preview;
    if (!p || !st.area) {
      ctx.fillStyle = '#8797a8';
      ctx.fillText('place the edited area M on the right to see the fused heights', 12, 20);
      return;
    }
    const s = p.side, r = st.area.radius;
    const xa = st.area.x - 1.6 * r, xb = st.area.x + 1.6 * r;
    const idx = [];
    for (let k = 0; k < s.x.length; k++) if (s.x[k] >= xa && s.x[k] <= xb) idx.push(k);
    if (!idx.length) return;
    let lo = Infinity, hi = -Infinity;
    for (const k of idx) { lo = Math.min(lo, s.before[k], s.after[k]); hi = Math.max(hi, s.before[k], s.after[k]); }
    const pad = 0.1 * (hi - lo || 1e-3);
    lo -= pad; hi += pad;
    const left = 56, right = c.width - 10, top = 10, bottom = c.height - 40;
    const X = (x) => left + ((x - xa) / (xb - xa)) * (right - left);
    const Y = (z) => bottom - ((z - lo) / (hi - lo)) * (bottom - top);
    // ζ as bars along the bottom band.
    ctx.fillStyle = 'rgba(255,157,61,0.75)';
    const bw = Math.max(1, ((right - left) * geometry(views.b).d) / (xb - xa) - 1);
    for (const k of idx) if (s.zeta[k] > 0) ctx.fillRect(X(s.x[k]) - bw / 2, c.height - 4 - 26 * s.zeta[k], bw, 26 * s.zeta[k]);
    const line = (ys, colour, dash) => {
      ctx.save();
      ctx.strokeStyle = colour; ctx.lineWidth = 2;
      if (dash) ctx.setLineDash([5, 4]);
      ctx.beginPath();
      idx.forEach((k, i) => (i ? ctx.lineTo(X(s.x[k]), Y(ys[k])) : ctx.moveTo(X(s.x[k]), Y(ys[k]))));
      ctx.stroke();
      ctx.restore();
    };
    line(s.before, '#9aa5b1', true);
    line(s.after, '#4fb3ff');
    // M's edge.
    ctx.strokeStyle = 'rgba(255,210,74,0.8)';
    for (const x of [st.area.x - r, st.area.x + r]) { ctx.beginPath(); ctx.moveTo(X(x), top); ctx.lineTo(X(x), bottom); ctx.stroke(); }
    ctx.fillStyle = '#8797a8';
    ctx.fillText(`${hi.toFixed(3)} m`, 4, top + 8);
    ctx.fillText(`${lo.toFixed(3)} m`, 4, bottom);
    ctx.fillText(`x ${xa.toFixed(3)} … ${xb.toFixed(3)} m at y = ${s.y.toFixed(3)} m`, left, c.height - 30 + 12);
  }

  // ---- selection ------------------------------------------------------------------------
  // One request in flight per kind; the latest wish is sent when it returns.
  function throttled(run) {
    let inflight = false, again = false;
    const go = async () => {
      if (inflight) { again = true; return; }
      inflight = true;
      try { await run(); } finally {
        inflight = false;
        if (again) { again = false; go(); }
      }
    };
    return go;
  }

  let selStart = 0;
  const requestSelect = throttled(async () => {
    const sel = { ...st.sel };
    const t0 = selStart || performance.now();
    selStart = 0;
    try {
      const r = await api('/api/select', sel);
      const t1 = performance.now();
      const s = st.scenes[sel.scene];
      const mask = new Uint8Array(Math.max(s.sites[0] * s.sites[1], ...(r.ids.length ? [r.ids[r.ids.length - 1] + 1] : [0])));
      for (const id of r.ids) mask[id] = 1;
      st.selIds = mask;
      st.selCount = r.count;
      await draw(views.a);
      const t2 = performance.now();
      requestAnimationFrame(() => {
        const ms = performance.now() - t0;
        editor.lastSelect = {
          click: sel, count: r.count, highlighted: views.a.highlighted, ids: r.ids,
          serverMs: r.millis, roundTripMs: t1 - t0, drawnMs: t2 - t0, feedbackMs: ms,
          shown: Number($('sel-count').textContent),
        };
        editor.counts.select++;
        $('sel-ms').textContent = `${ms.toFixed(1)} ms`;
      });
      $('sel-click').textContent = `click (${fmt(sel.x)}, ${fmt(sel.y)}) r ${fmt(sel.radius)} m, frame ${sel.frame}`;
      status(r.count ? `${r.count} particles selected` : 'the click selects nothing');
      if (st.area) requestPreview();
    } catch (e) {
      status(`select: ${e.message}`, true);
    }
  });

  let previewStart = 0;
  const requestPreview = throttled(async () => {
    if (!st.sel || !st.area || !st.selCount) return;
    const b = views.b;
    const body = { feature: { ...st.sel }, area: { ...st.area }, frame: frameOf(b), placement: placement() };
    const t0 = previewStart || performance.now();
    previewStart = 0;
    try {
      const r = await api('/api/preview', body);
      r.scene = body.area.scene;
      st.preview = r;
      await draw(b);
      drawSide();
      const ms = performance.now() - t0;
      editor.lastPreview = { request: body, answer: r, feedbackMs: ms };
      editor.counts.preview++;
      $('area-count').textContent = String(r.area_count);
      $('fused-count').textContent = String(r.fused);
      $('max-zeta').textContent = fmt(r.max_zeta, 2);
      $('varpi').textContent = fmt(r.varpi, 1);
      $('preview-ms').textContent = `${ms.toFixed(0)} ms`;
      status(`preview: ${r.fused} particles fused in frame ${r.frame}`);
    } catch (e) {
      st.preview = null;
      await draw(b);
      drawSide();
      status(`preview: ${e.message}`, true);
    }
  });

  function placement() {
    return {
      position: st.area ? [st.area.x, st.area.y] : null,
      rotation_deg: Number($('rotation').value),
      scale: Number($('scale').value),
      height_scale: Number($('height-scale').value),
    };
  }

  function showRadius(v) {
    $(`${v === views.a ? 'radius-a' : 'radius-b'}-val`).textContent = `${Number(v.radius.value).toFixed(3)} m`;
  }

  // ---- events ---------------------------------------------------------------------------
  function bindView(v) {
    v.canvas.addEventListener('mousemove', (ev) => { v.hover = eventDomain(v, ev); overlay(v); });
    v.canvas.addEventListener('mouseleave', () => { v.hover = null; overlay(v); });
    v.canvas.addEventListener('click', (ev) => {
      const t0 = performance.now();
      const [x, y] = eventDomain(v, ev);
      const click = { scene: v.scene, frame: frameOf(v), x, y, radius: Number(v.radius.value) };
      if (v === views.a) { st.sel = click; selStart = t0; requestSelect(); } else {
        st.area = click; previewStart = t0;
        if (!st.sel || !st.selCount) { status('select a feature on the left first', true); overlay(v); return; }
        requestPreview();
      }
    });
    v.radius.addEventListener('input', () => {
      showRadius(v);
      overlay(v);
      if (v === views.a && st.sel) { st.sel.radius = Number(v.radius.value); selStart = performance.now(); requestSelect(); }
      if (v === views.b && st.area) { st.area.radius = Number(v.radius.value); previewStart = performance.now(); requestPreview(); }
    });
    v.select.addEventListener('change', () => {
      v.scene = Number(v.select.value);
      if (v === views.a) { st.sel = null; st.selIds = null; st.selCount = 0; $('sel-count').textContent = '0'; }
      st.area = null; st.preview = null;
      layout(v);
      syncTimeline();
      draw(v);
      drawSide();
    });
  }

  for (const id of ['rotation', 'scale', 'height-scale']) {
    $(id).addEventListener('input', () => {
      $(`${id}-val`).textContent = id === 'rotation' ? `${$(id).value}°` : $(id).value;
      if (st.area) { previewStart = performance.now(); requestPreview(); }
    });
  }

  function syncTimeline() {
    const n = Math.max(st.scenes[views.a.scene].frames, st.scenes[views.b.scene].frames);
    $('frame').max = String(n - 1);
    if (st.t > n - 1) setFrame(0);
  }
  async function setFrame(t) {
    st.t = t;
    $('frame').value = String(t);
    $('frame-val').textContent = `frame ${t} (S ${frameOf(views.a)}, M ${frameOf(views.b)})`;
    await Promise.all([draw(views.a), draw(views.b)]);
    if (st.area && st.sel) await requestPreview();
  }
  $('frame').addEventListener('input', () => setFrame(Number($('frame').value)));
  $('play').addEventListener('click', () => {
    if (st.playing) {
      clearInterval(st.playing); st.playing = null; $('play').textContent = '▶ Play';
      return;
    }
    $('play').textContent = '❚❚ Pause';
    let busy = false;
    st.playing = setInterval(async () => {
      if (busy) return;
      busy = true;
      const n = Number($('frame').max) + 1;
      try { await setFrame((st.t + 1) % n); } finally { busy = false; }
    }, 100);
  });

  function takeName() {
    const n = $('name').value.trim();
    $('name').value = '';
    return n ? n : undefined;
  }

  async function action(what, run) {
    st.busy++;
    document.body.dataset.busy = String(st.busy);
    for (const b of ['save', 'apply', 'export']) $(b).disabled = true;
    try { return await run(); } catch (e) {
      status(`${what}: ${e.message}`, true);
      log(`${what} failed: ${e.message}`);
      return null;
    } finally {
      st.busy--;
      document.body.dataset.busy = String(st.busy);
      for (const b of ['save', 'apply', 'export']) $(b).disabled = false;
    }
  }

  async function saveFeature(name) {
    if (!st.sel || !st.selCount) throw new Error('select a feature first');
    const key = JSON.stringify(st.sel);
    const r = await api('/api/feature', { ...st.sel, name });
    st.saved.push({ key, index: r.feature, out: r.out });
    editor.lastSave = r;
    log(`saved feature ${r.feature}: ${r.particles} particles × ${r.frames} frames → ${r.out}`);
    status(`feature saved to ${r.out}`);
    return r;
  }

  $('save').addEventListener('click', () => action('save feature', () => saveFeature(takeName())));
  $('apply').addEventListener('click', () => action('apply fusion', async () => {
    if (!st.area) throw new Error('place the edited area M first');
    const key = JSON.stringify(st.sel);
    let saved = st.saved.find((s) => s.key === key);
    if (!saved) { await saveFeature(undefined); saved = st.saved[st.saved.length - 1]; }
    const r = await api('/api/apply', { feature: saved.index, area: { ...st.area }, placement: placement(), name: takeName() });
    editor.lastApply = r;
    log(`fused feature ${saved.index} into ${st.scenes[st.area.scene].name}: ${r.frames} frames → ${r.out} (scene ${r.scene})`);
    status(`fusion written to ${r.out}`);
    await loadScenes();
    return r;
  }));
  $('export').addEventListener('click', () => action('write batch TOML', async () => {
    const r = await api('/api/export', { name: takeName() });
    editor.lastExport = r;
    $('toml').textContent = r.toml;
    log(`batch file of ${r.ops} operations → ${r.out} (repeat with: fluidrec edit batch ${r.out})`);
    status(`batch file written to ${r.out}`);
    return r;
  }));

  async function loadScenes() {
    const r = await api('/api/scenes');
    st.scenes = r.scenes;
    $('out-dir').textContent = `writes into ${r.out}`;
    for (const v of Object.values(views)) {
      const keep = v.scene;
      v.select.textContent = '';
      for (const s of r.scenes) {
        const o = document.createElement('option');
        o.value = String(s.index);
        o.textContent = `${s.index}: ${s.name} (${s.frames} frames, ${s.sites[0]}×${s.sites[1]})`;
        v.select.appendChild(o);
      }
      v.select.value = String(keep);
    }
  }

  async function start() {
    await loadScenes();
    views.a.scene = 0;
    views.b.scene = st.scenes.length > 1 ? 1 : 0;
    for (const v of Object.values(views)) {
      v.select.value = String(v.scene);
      layout(v);
      bindView(v);
    }
    syncTimeline();
    await setFrame(0);
    drawSide();
    editor.ready = true;
    status('ready: click the left view to select a feature');
  }
  start().catch((e) => status(`cannot start: ${e.message}`, true));
})();

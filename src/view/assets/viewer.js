// avatarback view: a WebGL2 3D Gaussian splat viewer of a run's avatars.
//
// Each Gaussian is one instanced quad. The vertex shader projects its 3D covariance to the screen as the
// renderer does (EWA: Σ' = J W Σ Wᵀ Jᵀ with the Jacobian clamp, plus the 0.3 px² dilation and, for antialiased
// runs, the opacity compensation), and spans the quad along the eigenvectors of Σ' out to 3σ. The fragment shader
// evaluates the Gaussian and writes premultiplied colour; splats are drawn back to front (a 16-bit counting sort of
// view depth on the CPU, redone whenever the view changes) with ONE, ONE_MINUS_SRC_ALPHA blending.
'use strict';

(() => {
  const FLOATS = 13; // x y z, Σ xx xy xz yy yz zz, r g b, opacity (see src/view/splats.rs)
  const EXTENT = 3; // quad half-size in standard deviations
  const FOVY = (30 * Math.PI) / 180;
  const PLAY_FPS = 8;
  const $ = (id) => document.getElementById(id);

  // State the page (and a test probe) can read.
  const state = { eye: null, target: null, fovy: FOVY, run: null, variant: 'final', t: 0, url: '', count: 0, drawn: '', frames: 0, playing: false };
  window.avatarbackViewer = state;

  const camera = { yaw: 0, pitch: 0.15, dist: 1, target: [0, 0, 0], home: null };

  const VERTEX = `#version 300 es
precision highp float;
layout(location = 0) in vec2 corner;
layout(location = 1) in vec3 center;
layout(location = 2) in vec3 covA;   // xx xy xz
layout(location = 3) in vec3 covB;   // yy yz zz
layout(location = 4) in vec4 color;  // rgb, opacity
uniform mat4 view;
uniform vec2 focal;
uniform vec2 viewport;
uniform vec2 tanHalfFov;
uniform float eps2d;
uniform bool antialiased;
out vec4 vColor;
out vec2 vPos;
const float EXTENT = ${EXTENT.toFixed(1)};
void cull() { gl_Position = vec4(0.0, 0.0, 2.0, 1.0); }
void main() {
  vec4 t = view * vec4(center, 1.0);
  float d = -t.z;
  if (d < 0.01) { cull(); return; }
  vec2 uv = clamp(t.xy / d, -1.3 * tanHalfFov, 1.3 * tanHalfFov);
  mat3 J = mat3(focal.x / d, 0.0, 0.0,
                0.0, focal.y / d, 0.0,
                focal.x * uv.x / d, focal.y * uv.y / d, 0.0);
  mat3 S3 = mat3(covA.x, covA.y, covA.z,
                 covA.y, covB.x, covB.y,
                 covA.z, covB.y, covB.z);
  mat3 T = J * mat3(view);
  mat3 S = T * S3 * transpose(T);
  float a0 = S[0][0], b = S[0][1], c0 = S[1][1];
  float a = a0 + eps2d, c = c0 + eps2d;
  float det = a * c - b * b;
  if (!(det > 0.0)) { cull(); return; }
  float opacity = color.a;
  if (antialiased) opacity *= sqrt(max((a0 * c0 - b * b) / det, 0.0));
  float mid = 0.5 * (a + c);
  float r = sqrt(max(0.25 * (a - c) * (a - c) + b * b, 0.0));
  float l1 = mid + r, l2 = max(mid - r, 0.0);
  vec2 e1 = abs(b) > 1e-9 ? normalize(vec2(b, l1 - a)) : (a >= c ? vec2(1.0, 0.0) : vec2(0.0, 1.0));
  vec2 e2 = vec2(-e1.y, e1.x);
  vec2 offset = EXTENT * (corner.x * sqrt(l1) * e1 + corner.y * sqrt(l2) * e2);
  vec2 ndc = (focal * t.xy / d + offset) / (0.5 * viewport);
  gl_Position = vec4(ndc, 0.0, 1.0);
  vPos = EXTENT * corner;
  vColor = vec4(color.rgb, opacity);
}`;

  const FRAGMENT = `#version 300 es
precision highp float;
in vec4 vColor;
in vec2 vPos;
out vec4 outColor;
void main() {
  float alpha = min(0.99, vColor.a * exp(-0.5 * dot(vPos, vPos)));
  if (alpha < 1.0 / 255.0) discard;
  outColor = vec4(vColor.rgb * alpha, alpha);
}`;

  function setStatus(text) {
    $('status').textContent = text;
  }

  async function fetchOk(url) {
    const resp = await fetch(url);
    if (!resp.ok) throw new Error(`${url}: ${resp.status} ${await resp.text()}`);
    return resp;
  }

  // ---- GL set-up ---------------------------------------------------------------------------------------------

  function compile(gl, type, source) {
    const shader = gl.createShader(type);
    gl.shaderSource(shader, source);
    gl.compileShader(shader);
    if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(shader));
    return shader;
  }

  function makeRenderer(canvas) {
    const gl = canvas.getContext('webgl2', { antialias: false, alpha: false, depth: false, preserveDrawingBuffer: true });
    if (!gl) throw new Error('WebGL2 is not available in this browser');
    const program = gl.createProgram();
    gl.attachShader(program, compile(gl, gl.VERTEX_SHADER, VERTEX));
    gl.attachShader(program, compile(gl, gl.FRAGMENT_SHADER, FRAGMENT));
    gl.linkProgram(program);
    if (!gl.getProgramParameter(program, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(program));
    const uniforms = {};
    for (const name of ['view', 'focal', 'viewport', 'tanHalfFov', 'eps2d', 'antialiased']) {
      uniforms[name] = gl.getUniformLocation(program, name);
    }
    const vao = gl.createVertexArray();
    gl.bindVertexArray(vao);
    const quad = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, quad);
    gl.bufferData(gl.ARRAY_BUFFER, new Float32Array([-1, -1, 1, -1, -1, 1, 1, 1]), gl.STATIC_DRAW);
    gl.enableVertexAttribArray(0);
    gl.vertexAttribPointer(0, 2, gl.FLOAT, false, 0, 0);
    const instances = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, instances);
    const stride = FLOATS * 4;
    [[1, 3, 0], [2, 3, 3], [3, 3, 6], [4, 4, 9]].forEach(([loc, size, offset]) => {
      gl.enableVertexAttribArray(loc);
      gl.vertexAttribPointer(loc, size, gl.FLOAT, false, stride, offset * 4);
      gl.vertexAttribDivisor(loc, 1);
    });
    gl.bindVertexArray(null);
    return { gl, program, uniforms, vao, instances };
  }

  // ---- Camera ------------------------------------------------------------------------------------------------

  function eyePosition() {
    const { yaw, pitch, dist, target } = camera;
    return [
      target[0] + dist * Math.cos(pitch) * Math.sin(yaw),
      target[1] + dist * Math.sin(pitch),
      target[2] + dist * Math.cos(pitch) * Math.cos(yaw),
    ];
  }

  // Column-major look-at matrix (the camera looks down −z, +y up), as WebGL expects.
  function viewMatrix() {
    const eye = eyePosition();
    const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    const norm = (a) => {
      const l = Math.hypot(a[0], a[1], a[2]) || 1;
      return [a[0] / l, a[1] / l, a[2] / l];
    };
    const f = norm(sub(camera.target, eye));
    const s = norm(cross(f, [0, 1, 0]));
    const u = cross(s, f);
    return new Float32Array([
      s[0], u[0], -f[0], 0,
      s[1], u[1], -f[1], 0,
      s[2], u[2], -f[2], 0,
      -dot(s, eye), -dot(u, eye), dot(f, eye), 1,
    ]);
  }

  // Aim at the splats' opacity-weighted centre, far enough back that 95 % of them fit the view.
  function frameSplats(splats) {
    const { data, count } = splats;
    let w = 0;
    const c = [0, 0, 0];
    for (let i = 0; i < count; i++) {
      const a = data[i * FLOATS + 12];
      for (let k = 0; k < 3; k++) c[k] += a * data[i * FLOATS + k];
      w += a;
    }
    const target = c.map((v) => v / (w || 1));
    const dists = new Float32Array(count);
    for (let i = 0; i < count; i++) {
      const o = i * FLOATS;
      dists[i] = Math.hypot(data[o] - target[0], data[o + 1] - target[1], data[o + 2] - target[2]);
    }
    dists.sort();
    const radius = dists[Math.floor(0.95 * (count - 1))] || 0.1;
    camera.home = { target, dist: (1.15 * radius) / Math.sin(FOVY / 2) };
    resetView();
  }

  // The page's fragment may choose the first view: #yaw=150&pitch=10 (degrees; yaw 0 faces the avatar),
  // &variant=baseline, &t=3.
  const fragment = new URLSearchParams(location.hash.slice(1));
  const fragmentNumber = (key, fallback) => {
    const v = Number(fragment.get(key));
    return fragment.has(key) && Number.isFinite(v) ? v : fallback;
  };

  function resetView() {
    if (!camera.home) return;
    camera.target = camera.home.target.slice();
    camera.dist = camera.home.dist;
    camera.yaw = (fragmentNumber('yaw', 0) * Math.PI) / 180;
    camera.pitch = Math.max(-1.5, Math.min(1.5, (fragmentNumber('pitch', 8.6) * Math.PI) / 180));
  }

  // ---- Splats ------------------------------------------------------------------------------------------------

  function parseSplats(buffer) {
    const magic = new TextDecoder().decode(new Uint8Array(buffer, 0, 8));
    const header = new DataView(buffer, 0, 16);
    const count = header.getUint32(8, true);
    const floats = header.getUint32(12, true);
    if (magic !== 'ABSPLAT1' || floats !== FLOATS || buffer.byteLength !== 16 + count * FLOATS * 4) {
      throw new Error('the splat buffer is not in the expected layout');
    }
    return { count, data: new Float32Array(buffer, 16, count * FLOATS), sorted: new Float32Array(count * FLOATS) };
  }

  // Back to front: ascending view-space z (the camera looks down −z), 16-bit counting sort.
  function sortSplats(splats, view) {
    const { data, sorted, count } = splats;
    const depth = new Float32Array(count);
    let lo = Infinity;
    let hi = -Infinity;
    for (let i = 0; i < count; i++) {
      const o = i * FLOATS;
      const z = view[2] * data[o] + view[6] * data[o + 1] + view[10] * data[o + 2];
      depth[i] = z;
      if (z < lo) lo = z;
      if (z > hi) hi = z;
    }
    const scale = hi > lo ? 65535 / (hi - lo) : 0;
    const keys = new Uint16Array(count);
    const counts = new Uint32Array(65537);
    for (let i = 0; i < count; i++) {
      keys[i] = Math.min(65535, ((depth[i] - lo) * scale) | 0);
      counts[keys[i] + 1]++;
    }
    for (let k = 1; k < counts.length; k++) counts[k] += counts[k - 1];
    for (let i = 0; i < count; i++) {
      const to = counts[keys[i]]++ * FLOATS;
      const from = i * FLOATS;
      for (let k = 0; k < FLOATS; k++) sorted[to + k] = data[from + k];
    }
  }

  // ---- Drawing -----------------------------------------------------------------------------------------------

  function draw(r, splats) {
    const { gl, uniforms } = r;
    const canvas = gl.canvas;
    const dpr = window.devicePixelRatio || 1;
    const width = Math.max(1, Math.round(canvas.clientWidth * dpr));
    const height = Math.max(1, Math.round(canvas.clientHeight * dpr));
    if (canvas.width !== width || canvas.height !== height) {
      canvas.width = width;
      canvas.height = height;
    }
    const view = viewMatrix();
    state.eye = eyePosition();
    state.target = camera.target.slice();
    state.fovy = FOVY;
    const fy = height / 2 / Math.tan(FOVY / 2);
    const bg = state.run.background;
    gl.viewport(0, 0, width, height);
    gl.clearColor(bg[0], bg[1], bg[2], 1);
    gl.clear(gl.COLOR_BUFFER_BIT);
    if (!splats || splats.count === 0) return;
    sortSplats(splats, view);
    gl.useProgram(r.program);
    gl.uniformMatrix4fv(uniforms.view, false, view);
    gl.uniform2f(uniforms.focal, fy, fy);
    gl.uniform2f(uniforms.viewport, width, height);
    gl.uniform2f(uniforms.tanHalfFov, width / 2 / fy, height / 2 / fy);
    gl.uniform1f(uniforms.eps2d, state.run.render.eps2d);
    gl.uniform1i(uniforms.antialiased, state.run.render.antialiased ? 1 : 0);
    gl.bindBuffer(gl.ARRAY_BUFFER, r.instances);
    gl.bufferData(gl.ARRAY_BUFFER, splats.sorted, gl.DYNAMIC_DRAW);
    gl.disable(gl.DEPTH_TEST);
    gl.enable(gl.BLEND);
    gl.blendFunc(gl.ONE, gl.ONE_MINUS_SRC_ALPHA);
    gl.bindVertexArray(r.vao);
    gl.drawArraysInstanced(gl.TRIANGLE_STRIP, 0, 4, splats.count);
    gl.bindVertexArray(null);
  }

  // ---- Page --------------------------------------------------------------------------------------------------

  const SPLITS = [
    ['val', 'novel view'],
    ['test', 'held-out timesteps'],
    ['back', 'back views'],
  ];

  function formatScore(key, v) {
    if (typeof v !== 'number') return '–';
    if (Number.isInteger(v)) return String(v);
    return key.startsWith('psnr') ? v.toFixed(2) : v.toFixed(4);
  }

  function fillMetrics(run) {
    const table = $('metrics');
    const columns = run.avatarback ? [['baseline', 'GaussianAvatars'], ['final', 'AvatarBack']] : [['final', 'GaussianAvatars']];
    const m = run.metrics;
    const head = table.createTHead().insertRow();
    for (const text of ['metric', ...columns.map((c) => c[1])]) {
      const th = document.createElement('th');
      th.textContent = text;
      head.appendChild(th);
    }
    const body = table.createTBody();
    const addRow = (label, values, key) => {
      const row = body.insertRow();
      const th = document.createElement('th');
      th.textContent = label;
      row.appendChild(th);
      for (const v of values) row.insertCell().textContent = formatScore(key, v);
    };
    for (const [split, label] of SPLITS) {
      const keys = new Set();
      let images = 0;
      for (const [c] of columns) {
        const sc = m[c] && m[c][split];
        if (!sc) continue;
        images = sc.images || images;
        Object.keys(sc).filter((k) => k !== 'images' && typeof sc[k] === 'number').forEach((k) => keys.add(k));
      }
      if (keys.size === 0) continue;
      const section = body.insertRow();
      section.className = 'split';
      const th = document.createElement('th');
      th.colSpan = columns.length + 1;
      th.textContent = images ? `${label} (${images} images)` : label;
      section.appendChild(th);
      for (const key of keys) {
        addRow(key.toUpperCase(), columns.map(([c]) => m[c] && m[c][split] && m[c][split][key]), key);
      }
    }
    addRow('gaussians', columns.map(([c]) => m[c] && m[c].gaussians), 'gaussians');
    if (body.rows.length === 1 && !m.final) table.caption = 'no metrics.json in the run folder';
  }

  function fillSide(run) {
    const show = (figure, img, src) => {
      if (!src) return;
      $(img).src = src;
      $(figure).hidden = false;
    };
    show('comparison-figure', 'comparison', run.files.comparison);
    if (!run.files.comparison) show('turntable-figure', 'turntable', run.files.turntable);
    const links = $('links');
    for (const [key, text] of [['report', 'evaluation report'], ['turntable', 'turntable.png']]) {
      if (!run.files[key]) continue;
      const a = document.createElement('a');
      a.href = run.files[key];
      a.textContent = text;
      links.append(a, ' ');
    }
    fillMetrics(run);
  }

  async function main() {
    const renderer = makeRenderer($('canvas'));
    state.run = await (await fetchOk('/api/run.json')).json();
    const run = state.run;
    $('run-name').textContent = run.name;
    document.title = `${run.name} · avatarback view`;
    fillSide(run);

    const cache = new Map();
    let current = null;
    let redrawPending = false;
    let request = 0;

    async function load() {
      const url = `/api/splats?variant=${state.variant}&t=${state.t}`;
      const mine = ++request;
      let splats = cache.get(url);
      if (!splats) {
        setStatus('loading…');
        splats = parseSplats(await (await fetchOk(url)).arrayBuffer());
        if (cache.size > 64) cache.delete(cache.keys().next().value);
        cache.set(url, splats);
      }
      if (mine !== request) return;
      if (!camera.home) frameSplats(splats);
      current = splats;
      state.url = url;
      state.count = splats.count;
      setStatus(`${splats.count.toLocaleString('en')} Gaussians`);
      redraw();
    }
    const reload = () => load().catch(fail);

    const toggle = $('toggle');
    for (const v of run.variants) {
      const b = document.createElement('button');
      b.type = 'button';
      b.dataset.variant = v.key;
      b.textContent = v.label;
      b.addEventListener('click', () => {
        state.variant = v.key;
        for (const other of toggle.children) other.setAttribute('aria-pressed', String(other === b));
        reload();
      });
      toggle.appendChild(b);
    }
    const wanted = fragment.get('variant') || 'final';
    state.variant = run.variants.some((v) => v.key === wanted) ? wanted : run.variants[run.variants.length - 1].key;
    for (const b of toggle.children) b.setAttribute('aria-pressed', String(b.dataset.variant === state.variant));

    const slider = $('timestep');
    slider.max = String(Math.max(0, run.timesteps - 1));
    slider.disabled = run.timesteps < 2;
    $('play').disabled = run.timesteps < 2;
    state.t = Math.min(Math.max(0, Math.round(fragmentNumber('t', 0))), Math.max(0, run.timesteps - 1));
    slider.value = String(state.t);
    $('timestep-value').textContent = String(state.t);
    const setTimestep = (t) => {
      state.t = t;
      slider.value = String(t);
      $('timestep-value').textContent = String(t);
      reload();
    };
    slider.addEventListener('input', () => setTimestep(Number(slider.value)));
    let timer = null;
    $('play').addEventListener('click', () => {
      state.playing = !timer;
      $('play').textContent = state.playing ? 'Pause' : 'Play';
      if (timer) {
        clearInterval(timer);
        timer = null;
      } else {
        timer = setInterval(() => setTimestep((state.t + 1) % run.timesteps), 1000 / PLAY_FPS);
      }
    });

    const canvas = $('canvas');
    let drag = null;
    canvas.addEventListener('pointerdown', (e) => {
      drag = { x: e.clientX, y: e.clientY };
      canvas.setPointerCapture(e.pointerId);
    });
    canvas.addEventListener('pointermove', (e) => {
      if (!drag) return;
      camera.yaw -= (e.clientX - drag.x) * 0.008;
      camera.pitch = Math.max(-1.5, Math.min(1.5, camera.pitch + (e.clientY - drag.y) * 0.008));
      drag = { x: e.clientX, y: e.clientY };
      redraw();
    });
    const endDrag = () => {
      drag = null;
    };
    canvas.addEventListener('pointerup', endDrag);
    canvas.addEventListener('pointercancel', endDrag);
    canvas.addEventListener(
      'wheel',
      (e) => {
        e.preventDefault();
        camera.dist *= Math.exp(e.deltaY * 0.001);
        redraw();
      },
      { passive: false },
    );
    canvas.addEventListener('dblclick', () => {
      resetView();
      redraw();
    });
    window.addEventListener('resize', () => {
      redraw();
    });

    // Drawn on demand: one animation frame per change (view, avatar, timestep or size).
    function drawNow() {
      redrawPending = false;
      if (!current) return;
      draw(renderer, current);
      state.frames++;
      state.drawn = state.url;
      document.body.dataset.drawn = state.url;
    }
    function redraw() {
      if (redrawPending) return;
      redrawPending = true;
      requestAnimationFrame(drawNow);
    }
    await load();
  }

  function fail(err) {
    setStatus(`error: ${err.message}`);
    console.error(err);
  }

  main().catch(fail);
})();

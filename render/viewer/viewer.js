// shadingrig view: the rig live in WebGL2 (no libraries). The page's data are the JSON in #sr-data (written by
// shadingrig.render._viewer); the GLSL is in the page's x-shader/x-glsl script tags. window.shadingrig is
// the page's API (used by the tests and the benchmark): state, ready, error, readTones(), timeFrames(), set().
(function () {
  "use strict";
  const marks = { start: performance.now() };
  const D = JSON.parse(document.getElementById("sr-data").textContent);
  marks.parsed = performance.now();
  const $ = (id) => document.getElementById(id);
  const api = { ready: false, error: null, data: D };
  window.shadingrig = api;

  // ---------------------------------------------------------------- small vector maths
  const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
  const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
  const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
  const mul = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
  const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
  const norm = (a) => Math.hypot(a[0], a[1], a[2]);
  const unit = (a) => { const n = norm(a); return n > 0 ? mul(a, 1 / n) : a; };
  function rotate(v, axis, ang) {  // Rodrigues
    const k = unit(axis), c = Math.cos(ang), s = Math.sin(ang);
    return add(add(mul(v, c), mul(cross(k, v), s)), mul(k, dot(k, v) * (1 - c)));
  }
  function slerp(a, b, t) {
    const om = Math.acos(Math.max(-1, Math.min(1, dot(a, b))));
    if (om < 1e-6) return a.slice();
    const s = Math.sin(om);
    return unit(add(mul(a, Math.sin((1 - t) * om) / s), mul(b, Math.sin(t * om) / s)));
  }
  function b64bytes(s) {
    const bin = atob(s), out = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }
  // MODEL.md: L = (cos el sin az, sin el, cos el cos az) for Y up; (x, y, z) -> (x, -z, y) for Z up
  function lightFromAngles(az, el) {
    const a = az * Math.PI / 180, e = el * Math.PI / 180;
    const v = [Math.cos(e) * Math.sin(a), Math.sin(e), Math.cos(e) * Math.cos(a)];
    return D.up === "Z" ? [v[0], -v[2], v[1]] : v;
  }
  function anglesFromLight(L) {
    const v = D.up === "Z" ? [L[0], L[2], -L[1]] : L;
    return [Math.atan2(v[0], v[2]) * 180 / Math.PI, Math.asin(Math.max(-1, Math.min(1, v[1]))) * 180 / Math.PI];
  }

  // ---------------------------------------------------------------- state, from the defaults and the URL
  const Q = new URLSearchParams(location.search);
  const cam0 = Q.has("camera") ? JSON.parse(Q.get("camera")) : D.camera;
  const fixedSize = Q.has("camera") && cam0.width && cam0.height;
  const S = api.state = {
    cam: { position: cam0.position.slice(), target: cam0.target.slice(), up: unit(cam0.up || D.upAxis),
           projection: cam0.projection || "perspective", fov: cam0.fov || 30, ortho: cam0.ortho_height || 1 },
    light: unit(D.light),
    frame: D.frames ? D.frames[0] : 0,
    mode: 0, only: 0, influence: false, locators: false, output: Q.get("output") === "tones" ? 1 : 0,
    overlay: true, overlayOpacity: 0.5, playing: false,
  };
  if (Q.has("light")) S.light = unit(Q.get("light").split(",").map(Number));
  if (Q.has("azimuth") && Q.has("elevation")) S.light = lightFromAngles(+Q.get("azimuth"), +Q.get("elevation"));
  if (Q.has("frame")) S.frame = +Q.get("frame");
  const modeArg = Q.get("mode") || "rig";
  if (modeArg === "plain") S.mode = 1;
  else if (modeArg.startsWith("edit:")) {
    S.mode = 2;
    S.only = D.edits.findIndex((e) => e.name === modeArg.slice(5));
    if (S.only < 0) S.only = 0;
  }
  S.influence = Q.get("influence") === "1";
  S.locators = Q.get("locators") === "1";
  if (Q.get("ui") === "0") document.body.classList.add("bare");

  // ---------------------------------------------------------------- WebGL2
  const canvas = $("sr-canvas");
  const gl = canvas.getContext("webgl2", { antialias: false, preserveDrawingBuffer: false, alpha: true });
  if (!gl) {
    api.error = "This viewer needs WebGL2, which this browser does not offer here (it may be turned off, or the " +
      "graphics driver blocked). Open the file in a current Firefox, Chrome, Edge or Safari with hardware " +
      "acceleration on.";
    $("sr-message").textContent = api.error;
    document.body.classList.add("failed");
    document.body.dataset.state = "no-webgl2";
    api.ready = true;
    return;
  }
  const floatTargets = !!gl.getExtension("EXT_color_buffer_float") && Q.get("blend") !== "inline";
  api.blendPass = floatTargets;
  const src = (id) => document.getElementById(id).textContent;
  function compile(type, text) {
    const sh = gl.createShader(type);
    gl.shaderSource(sh, text);
    gl.compileShader(sh);
    if (!gl.getShaderParameter(sh, gl.COMPILE_STATUS)) throw new Error("GLSL: " + gl.getShaderInfoLog(sh));
    return sh;
  }
  function program(vs, fs) {
    const p = gl.createProgram();
    gl.attachShader(p, compile(gl.VERTEX_SHADER, vs));
    gl.attachShader(p, compile(gl.FRAGMENT_SHADER, fs));
    gl.linkProgram(p);
    if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error("GLSL link: " + gl.getProgramInfoLog(p));
    const u = {};
    const n = gl.getProgramParameter(p, gl.ACTIVE_UNIFORMS);
    for (let i = 0; i < n; i++) { const a = gl.getActiveUniform(p, i); u[a.name] = gl.getUniformLocation(p, a.name); }
    return { p, u };
  }
  const V = "#version 300 es\n";
  const quadVS = V + "void main() { vec2 q = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));" +
    " gl_Position = vec4(q * 2.0 - 1.0, 0.0, 1.0); }";
  // where the blended edits go: a uniform buffer (fastest), a float texture (more edits than a uniform block
  // holds), or nowhere (no float render targets: the blend runs at every pixel)
  const PARAM_TEXELS = 7;  // the blend pass's texels per edit (blend.frag.glsl)
  const uboEdits = floatTargets && D.edits.length > 0 && Q.get("blend") !== "texture" &&
    16 * PARAM_TEXELS * D.edits.length <= gl.getParameter(gl.MAX_UNIFORM_BLOCK_SIZE);
  api.paramsIn = !floatTargets ? "inline" : uboEdits ? "uniform buffer" : "texture";
  // culling (render/_clusters.py): the mesh drawn cluster by cluster, each with the edits that can reach it
  // (where the blend pass runs, so that its output can be read back; the edit list is a uniform array of
  // ivec4s, up to MAX_CULLED edits, well inside WebGL2's 224 fragment uniform vectors beside the rest)
  const MAX_CULLED = 512;
  const cullOn = floatTargets && D.edits.length > 0 && D.edits.length <= MAX_CULLED && D.mesh.clusters &&
    D.mesh.clusters.count > 0 && Q.get("cull") !== "0";
  api.culling = cullOn;
  const defines = (!floatTargets ? "#define INLINE_BLEND\n" : uboEdits ? `#define UBO_EDITS ${D.edits.length}\n` : "") +
    (cullOn ? `#define CULL_EDITS ${D.edits.length}\n` : "");
  const shade = program(V + src("sr-shade-vert"),
    V + defines + src("sr-model") + (floatTargets ? "" : src("sr-blend")) + src("sr-shade-frag"));
  // the depth pass: the mesh's depth first, so that the shading pass shades each pixel once (no overdraw)
  const depthOnly = program(V + src("sr-shade-vert"), V + "precision highp float;\nout vec4 o;\nvoid main() { o = vec4(0.0); }");
  const blend = floatTargets ? program(quadVS, V + src("sr-model") + src("sr-blend") + src("sr-blend-frag")) : null;
  marks.compiled = performance.now();

  // the rig's tables: one RGBA32F texture, 2048 texels a row
  const tables = new Float32Array(b64bytes(D.tables).buffer);
  const texels = tables.length / 4, rows = Math.max(1, Math.ceil(texels / 2048));
  const padded = new Float32Array(2048 * rows * 4);
  padded.set(tables);
  const dataTex = gl.createTexture();
  gl.activeTexture(gl.TEXTURE0);
  gl.bindTexture(gl.TEXTURE_2D, dataTex);
  gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA32F, 2048, rows, 0, gl.RGBA, gl.FLOAT, padded);
  for (const [k, v] of [[gl.TEXTURE_MIN_FILTER, gl.NEAREST], [gl.TEXTURE_MAG_FILTER, gl.NEAREST]]) gl.texParameteri(gl.TEXTURE_2D, k, v);
  const nE = Math.max(1, D.edits.length);
  let paramTex = null, paramFbo = null, paramUbo = null;
  if (floatTargets) {
    paramTex = gl.createTexture();
    gl.activeTexture(gl.TEXTURE1);
    gl.bindTexture(gl.TEXTURE_2D, paramTex);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGBA32F, PARAM_TEXELS, nE, 0, gl.RGBA, gl.FLOAT, null);
    for (const [k, v] of [[gl.TEXTURE_MIN_FILTER, gl.NEAREST], [gl.TEXTURE_MAG_FILTER, gl.NEAREST]]) gl.texParameteri(gl.TEXTURE_2D, k, v);
    if (uboEdits) {
      paramUbo = gl.createBuffer();
      gl.bindBuffer(gl.PIXEL_PACK_BUFFER, paramUbo);
      gl.bufferData(gl.PIXEL_PACK_BUFFER, 16 * PARAM_TEXELS * nE, gl.DYNAMIC_COPY);
      gl.bindBuffer(gl.PIXEL_PACK_BUFFER, null);
      gl.uniformBlockBinding(shade.p, gl.getUniformBlockIndex(shade.p, "Edits"), 0);
    }
    paramFbo = gl.createFramebuffer();
    gl.bindFramebuffer(gl.FRAMEBUFFER, paramFbo);
    gl.framebufferTexture2D(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.TEXTURE_2D, paramTex, 0);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  }

  // the mesh: float32 positions and normals, uint32 triangles
  const M = D.mesh;
  const vao = gl.createVertexArray();
  gl.bindVertexArray(vao);
  // attribute slots 0 and 1 (shade.vert.glsl's layout), for both programs
  for (const [loc, b64] of [[0, M.vertices], [1, M.normals]]) {
    const buf = gl.createBuffer();
    gl.bindBuffer(gl.ARRAY_BUFFER, buf);
    gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(b64bytes(b64).buffer), gl.STATIC_DRAW);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, 3, gl.FLOAT, false, 0, 0);
  }
  const ibuf = gl.createBuffer();
  gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, ibuf);
  gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, new Uint32Array(b64bytes(M.faces).buffer), gl.STATIC_DRAW);
  gl.bindVertexArray(null);
  const nIndex = 3 * M.faces_count;

  function setModelUniforms(u) {
    gl.uniform1i(u.uData, 0);
    gl.uniform1i(u.uEditBase, D.bases.edit);
    gl.uniform1i(u.uKeyBase, D.bases.key);
    gl.uniform1i(u.uTriBase, D.bases.tri);
    gl.uniform1i(u.uSegBase, D.bases.seg);
    gl.uniform1i(u.uNumEdits, D.edits.length);
    gl.uniform1i(u.uDrive, D.drive === "frame" ? 1 : 0);
    gl.uniform1i(u.uInterp, D.interpolation === "spherical-gaussian" ? 1 : 0);
    gl.uniform1f(u.uKappa, D.kappa);
    gl.uniform3fv(u.uLight, S.light);
    gl.uniform1f(u.uFrame, S.frame);
    gl.uniform3fv(u.uUp, D.upAxis);
    gl.uniform3fv(u.uFwd, D.fwdAxis);
  }

  // ---------------------------------------------------------------- camera (render/_camera.py's conventions)
  function camFrame(c) {
    const f = unit(sub(c.target, c.position));
    const r = unit(cross(f, c.up));
    return { r, u: cross(r, f), f };
  }
  function viewProj(c, w, h) {
    const { r, u, f } = camFrame(c);
    const R = 0.5 * M.diagonal * 1.02;
    const dist = dot(sub(M.centre, c.position), f);
    const ortho = c.projection === "orthographic";
    const far = Math.max(dist + R, 1e-6);
    const near = ortho ? Math.max(dist - R, 0) : Math.max(dist - R, far * 1e-4);
    const view = [r[0], u[0], -f[0], 0, r[1], u[1], -f[1], 0, r[2], u[2], -f[2], 0,
      -dot(r, c.position), -dot(u, c.position), dot(f, c.position), 1];
    const a = w / h;
    let P;
    if (ortho) {
      const hh = c.ortho / 2;
      P = [1 / (hh * a), 0, 0, 0, 0, 1 / hh, 0, 0, 0, 0, -2 / (far - near), 0, 0, 0, -(far + near) / (far - near), 1];
    } else {
      const k = Math.tan(c.fov * Math.PI / 360);
      P = [1 / (k * a), 0, 0, 0, 0, 1 / k, 0, 0, 0, 0, (far + near) / (near - far), -1, 0, 0, 2 * far * near / (near - far), 0];
    }
    const out = new Float32Array(16);
    for (let i = 0; i < 4; i++) for (let j = 0; j < 4; j++) {
      let s = 0;
      for (let k = 0; k < 4; k++) s += P[k * 4 + i] * view[j * 4 + k];
      out[j * 4 + i] = s;
    }
    return out;
  }
  function project(m, p, w, h) {  // rig space -> CSS pixels of the canvas (x right, y down), null behind
    const x = m[0] * p[0] + m[4] * p[1] + m[8] * p[2] + m[12], y = m[1] * p[0] + m[5] * p[1] + m[9] * p[2] + m[13];
    const ww = m[3] * p[0] + m[7] * p[1] + m[11] * p[2] + m[15];
    if (ww <= 0) return null;
    return [(x / ww + 1) * w / 2, (1 - y / ww) * h / 2];
  }

  // ---------------------------------------------------------------- drawing
  const canvas2d = $("sr-overlay"), ctx2d = canvas2d.getContext("2d");
  function resize() {
    if (fixedSize) {
      canvas.width = cam0.width; canvas.height = cam0.height;
      canvas.style.width = cam0.width + "px"; canvas.style.height = cam0.height + "px";
    } else {
      const box = $("sr-stage").getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
      canvas.width = Math.max(1, Math.round(box.width * dpr)); canvas.height = Math.max(1, Math.round(box.height * dpr));
      canvas.style.width = box.width + "px"; canvas.style.height = box.height + "px";
    }
    canvas2d.width = canvas.clientWidth; canvas2d.height = canvas.clientHeight;
    canvas2d.style.width = canvas.style.width; canvas2d.style.height = canvas.style.height;
  }

  function runBlend() {
    if (!floatTargets || D.edits.length === 0) return;
    gl.useProgram(blend.p);
    setModelUniforms(blend.u);
    gl.bindFramebuffer(gl.FRAMEBUFFER, paramFbo);
    gl.viewport(0, 0, PARAM_TEXELS, nE);
    gl.disable(gl.DEPTH_TEST);
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    if (paramUbo) {  // copied on the GPU, row e of the target to texels 7e .. 7e + 6 of the buffer
      gl.bindBuffer(gl.PIXEL_PACK_BUFFER, paramUbo);
      gl.readPixels(0, 0, PARAM_TEXELS, nE, gl.RGBA, gl.FLOAT, 0);
      gl.bindBuffer(gl.PIXEL_PACK_BUFFER, null);
    }
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  }

  // ---------------------------------------------------------------- culling edits, cluster by cluster
  // Per frame, the blend pass's output (EditF, 7 texels an edit) is read back and each cluster keeps the edits
  // whose push can be non-zero on it: a bound that says "no" only where MODEL.md's push is exactly 0 (beyond
  // the falloff radius, normal weight <= 0, outside the warp's hemisphere mask) or below PUSH_EPS (the shape's
  // tail). Neighbouring clusters with the same edits are one draw. docs/viewer.md gives the bounds.
  const clRanges = cullOn ? new Uint32Array(b64bytes(D.mesh.clusters.ranges).buffer) : null;
  const clBounds = cullOn ? new Float32Array(b64bytes(D.mesh.clusters.bounds).buffer) : null;
  const paramsCPU = cullOn ? new Float32Array(4 * PARAM_TEXELS * nE) : null;
  const activeArg = cullOn ? new Int32Array(4 * Math.ceil(D.edits.length / 4)) : null;
  const K_W = 10.0, HALF_PI = Math.PI / 2, EDGE = 1e-4, PUSH_EPS = 1e-6;
  const angle = (ax, ay, az, bx, by, bz) => Math.acos(Math.max(-1, Math.min(1, ax * bx + ay * by + az * bz)));
  // whether edit e (EditF at P[28e ..]) can push anywhere on cluster c (bounds B[8c ..]: centre, radius, axis, phi)
  function reaches(P, e, B, c) {
    const o = 4 * PARAM_TEXELS * e, b = 8 * c;
    const G = P[o + 3];
    if (G === 0) return false;
    const R = B[b + 3], vx = P[o] - B[b], vy = P[o + 1] - B[b + 1], vz = P[o + 2] - B[b + 2];
    const dist = Math.hypot(vx, vy, vz);
    if (!(dist > R)) return true;  // the locator inside the cluster's sphere (or NaN)
    if (dist - R >= P[o + 24]) return false;  // 7. beyond rho: omega = 0
    const dx = vx / dist, dy = vy / dist, dz = vz / dist;  // the direction to the locator from the centre
    const beta = Math.asin(Math.min(1, R / dist)) + EDGE;  // ... and from every point of the sphere within beta
    // 8. normal weight: gamma <= 0 where (1 - k_n) n.d + k_n s.d <= 0 (s the unit direction from the pivot)
    const kn = P[o + 19], sx = B[b] - P[o + 16], sy = B[b + 1] - P[o + 17], sz = B[b + 2] - P[o + 18];
    const sl = Math.hypot(sx, sy, sz);
    if (sl > R) {
      const phi = B[b + 7];
      const nd = phi < Math.PI ? Math.cos(Math.max(0, angle(B[b + 4], B[b + 5], B[b + 6], dx, dy, dz) - phi - EDGE - beta)) : 1;
      const sd = Math.cos(Math.max(0, angle(sx / sl, sy / sl, sz / sl, dx, dy, dz) - Math.asin(R / sl) - EDGE - beta));
      if ((1 - kn) * nd + kn * sd < -1e-6) return false;
    }
    // 2.-6. lit-sphere coordinates: q of the centre's direction, and a disc of radius delta around it holds
    // every point's (the projection stretches angles by at most theta / sin theta)
    const ex = dx * P[o + 8] + dy * P[o + 9] + dz * P[o + 10];
    const ey = dx * P[o + 12] + dy * P[o + 13] + dz * P[o + 14];
    const ez = dx * P[o + 4] + dy * P[o + 5] + dz * P[o + 6];
    const r = Math.hypot(ex, ey), th = Math.atan2(r, ez), thMax = th + beta;
    if (thMax >= 0.95 * Math.PI) return true;
    const ips = P[o + 7], k = r > 1e-12 ? th / r : 1;
    const qx = k * ex * ips, qy = k * ey * ips, cr = P[o + 11], sr = P[o + 15];
    const q1 = cr * qx - sr * qy, q2 = sr * qx + cr * qy;
    const delta = beta * (thMax > 1e-6 ? thMax / Math.sin(thMax) : 1) * ips;
    const bu = P[o + 20], be = P[o + 21], wn = Math.hypot(bu, be);
    if (K_W * (Math.abs(bu * q1 + be * q2) - wn * delta) >= HALF_PI * (1 + 1e-4)) return false;  // 5. the mask
    // 6. shape: the warp turns about w, so |warped q| >= |q - w| - |w|; E = lam u^2 + |v|^(2 - s) / lam is at
    // least min(lam rr^2, rr^(2 - s) / lam) on the circle |(u, v)| = rr (concave in v^2 for s >= 0)
    const rr = Math.max(0, Math.hypot(q1 - bu, q2 - be) - delta - wn), lam = P[o + 22], a = 2 * P[o + 23];
    const E = a <= 2 ? Math.min(lam * rr * rr, Math.pow(rr, a) / lam) : Math.min(lam * rr * rr / 2, Math.pow(rr / Math.SQRT2, a) / lam);
    return Math.abs(G) * Math.exp(-E) >= PUSH_EPS;
  }
  // the draws of the shading pass: [first triangle, count, edits], neighbouring clusters with the same edits merged
  // the blend pass's output, the first `texels` texels of every edit's row, into `px` (4 floats a texel)
  function readParams(texels, px) {
    gl.bindFramebuffer(gl.FRAMEBUFFER, paramFbo);
    gl.readPixels(0, 0, texels, nE, gl.RGBA, gl.FLOAT, px);
    gl.bindFramebuffer(gl.FRAMEBUFFER, null);
    return px;
  }
  function cullDraws() {
    readParams(PARAM_TEXELS, paramsCPU);
    const draws = [], C = D.mesh.clusters.count;
    let key = null, weighted = 0;
    for (let c = 0; c < C; c++) {
      const list = [];
      for (let e = 0; e < D.edits.length; e++) if ((S.mode !== 2 || e === S.only) && reaches(paramsCPU, e, clBounds, c)) list.push(e);
      const first = clRanges[2 * c], count = clRanges[2 * c + 1], k = list.join(",");
      weighted += list.length * count;
      if (k === key) draws[draws.length - 1][1] += count;
      else draws.push([first, count, list]);
      key = k;
    }
    api.cullStats = { draws: draws.length, clusters: C, meanEdits: weighted / Math.max(1, D.mesh.faces_count), edits: D.edits.length };
    return draws;
  }

  let depthPass = Q.get("depthpass") !== "0";
  api.setDepthPass = (on) => { depthPass = !!on; };
  function draw(output) {
    runBlend();
    const w = canvas.width, h = canvas.height, t = D.toon, u = shade.u, m = viewProj(S.cam, w, h);
    gl.viewport(0, 0, w, h);
    gl.clearColor(0, 0, 0, 0);
    gl.enable(gl.DEPTH_TEST);
    gl.depthMask(true);
    gl.depthFunc(gl.LESS);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    gl.bindVertexArray(vao);
    // 1. depth only
    if (depthPass) {
      gl.colorMask(false, false, false, false);
      gl.useProgram(depthOnly.p);
      gl.uniformMatrix4fv(depthOnly.u.uViewProj, false, m);
      gl.drawElements(gl.TRIANGLES, nIndex, gl.UNSIGNED_INT, 0);
    }
    // 2. shading, where the depth is the nearest
    gl.colorMask(true, true, true, true);
    gl.depthMask(false);
    gl.depthFunc(gl.LEQUAL);
    gl.useProgram(shade.p);
    setModelUniforms(u);
    if (floatTargets && !paramUbo) {
      gl.activeTexture(gl.TEXTURE1);
      gl.bindTexture(gl.TEXTURE_2D, paramTex);
      gl.uniform1i(u.uParams, 1);
    }
    if (paramUbo) gl.bindBufferBase(gl.UNIFORM_BUFFER, 0, paramUbo);
    gl.uniformMatrix4fv(u.uViewProj, false, m);
    gl.uniform1i(u.uMode, D.edits.length ? S.mode : 1);
    gl.uniform1i(u.uOnly, S.only);
    gl.uniform1i(u.uOutput, output);
    gl.uniform1i(u.uInfluence, S.influence ? 1 : 0);
    gl.uniform3fv(u.uCamPos, S.cam.position);
    gl.uniform3fv(u.uCamDir, camFrame(S.cam).f);
    gl.uniform1i(u.uOrtho, S.cam.projection === "orthographic" ? 1 : 0);
    gl.uniform1f(u.uShadowT, t.shadow_threshold);
    gl.uniform1i(u.uUseHi, t.highlight_threshold === null ? 0 : 1);
    gl.uniform1f(u.uHiT, t.highlight_threshold === null ? 1 : t.highlight_threshold);
    gl.uniform1i(u.uUseOutline, t.outline_threshold === null ? 0 : 1);
    gl.uniform1f(u.uOutlineT, t.outline_threshold === null ? 0 : t.outline_threshold);
    gl.uniform3fv(u.uBase, t.base_color);
    gl.uniform1f(u.uShadeI, t.shade_intensity);
    gl.uniform1f(u.uHiI, t.highlight_intensity);
    gl.uniform3fv(u.uOutlineColor, t.outline_color);
    if (cullOn && S.mode !== 1 && D.edits.length) {
      for (const [first, count, list] of cullDraws()) {
        activeArg.fill(0);
        activeArg.set(list);
        gl.uniform1i(u.uNumActive, list.length);
        gl.uniform4iv(u["uActive[0]"], activeArg);
        gl.drawElements(gl.TRIANGLES, 3 * count, gl.UNSIGNED_INT, 12 * first);
      }
    } else {
      if (cullOn) gl.uniform1i(u.uNumActive, 0);
      gl.drawElements(gl.TRIANGLES, nIndex, gl.UNSIGNED_INT, 0);
    }
    gl.bindVertexArray(null);
    gl.depthMask(true);
  }

  // the blended locators, read back from the blend pass (rig space)
  function locators() {
    if (!floatTargets || D.edits.length === 0) return [];
    const px = readParams(1, new Float32Array(4 * nE));  // texel 0 of each edit: [pe, G]
    return D.edits.map((e, i) => ({ name: e.name, position: [px[4 * i], px[4 * i + 1], px[4 * i + 2]], gain: px[4 * i + 3] }));
  }
  api.locators = () => { runBlend(); return locators(); };

  function drawOverlay() {
    const w = canvas2d.width, h = canvas2d.height;
    ctx2d.clearRect(0, 0, w, h);
    if (!S.locators) return;
    const m = viewProj(S.cam, w, h);
    ctx2d.font = "12px sans-serif";
    for (const [i, loc] of locators().entries()) {
      if (S.mode === 2 && i !== S.only) continue;
      const q = project(m, loc.position, w, h);
      if (!q) continue;
      ctx2d.fillStyle = loc.gain > 0 ? "#ffbe00" : loc.gain < 0 ? "#00c8ff" : "#c8c8c8";
      ctx2d.strokeStyle = "#000";
      ctx2d.beginPath(); ctx2d.arc(q[0], q[1], 5, 0, 2 * Math.PI); ctx2d.fill(); ctx2d.stroke();
      ctx2d.fillText(loc.name, q[0] + 8, q[1] - 6);
    }
  }

  // the keyframes' paintings (--job), shown when the view is at a key's camera and light
  function atKeyframe() {
    if (!D.keyframes) return null;
    const tol = 1e-4 * M.diagonal;
    for (const k of D.keyframes) {
      const c = k.camera;
      if (norm(sub(c.position, S.cam.position)) > tol || norm(sub(c.target, S.cam.target)) > tol) continue;
      if (dot(unit(c.up), S.cam.up) < 1 - 1e-6 || dot(unit(k.light), S.light) < 1 - 1e-6) continue;
      if (D.drive === "frame" && k.frame !== null && Math.abs(k.frame - S.frame) > 1e-6) continue;
      return k;
    }
    return null;
  }
  function showPainting() {
    const img = $("sr-painting"), k = S.overlay ? atKeyframe() : null;
    api.paintingShown = k ? k.name : null;
    if (!k) { img.style.display = "none"; return; }
    const h = canvas.clientHeight, w = h * k.camera.width / k.camera.height;
    img.src = k.image;
    Object.assign(img.style, { display: "block", height: h + "px", width: w + "px", opacity: S.overlayOpacity,
      left: (canvas.clientWidth - w) / 2 + "px" });
  }

  let pending = false;
  function render() {
    pending = false;
    draw(S.output);
    drawOverlay();
    showPainting();
    drawSphere();
    syncControls();
  }
  function invalidate() { if (!pending) { pending = true; requestAnimationFrame(render); } }
  api.render = render;

  // tone codes of the current view at the canvas's size: a base64 string of (tone + 1) bytes, row 0 at the top
  api.readTones = function () {
    draw(1);
    const w = canvas.width, h = canvas.height, px = new Uint8Array(4 * w * h);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, px);
    const out = new Uint8Array(w * h);
    for (let i = 0; i < h; i++) for (let j = 0; j < w; j++) {
      const a = px[4 * ((h - 1 - i) * w + j) + 3];
      out[i * w + j] = a === 0 ? 0 : Math.round(px[4 * ((h - 1 - i) * w + j)] / 50);
    }
    render();
    let s = "";
    for (let i = 0; i < out.length; i += 8192) s += String.fromCharCode.apply(null, out.subarray(i, i + 8192));
    return { width: w, height: h, tones: btoa(s) };
  };
  // mean milliseconds a frame over n frames (light moving a little each frame; a 1-pixel read waits for each)
  api.timeFrames = function (n, mode) {
    const keep = [S.mode, S.light];
    S.mode = mode === "plain" ? 1 : 0;
    const px = new Uint8Array(4);
    draw(0); gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
    const t0 = performance.now();
    for (let i = 0; i < n; i++) {
      S.light = unit(rotate(keep[1], D.upAxis, 0.002 * (i + 1)));
      draw(0);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
    }
    const ms = (performance.now() - t0) / n;
    [S.mode, S.light] = keep;
    render();
    return ms;
  };
  api.set = function (o) {
    if (o.light) S.light = unit(o.light);
    if (o.frame !== undefined) S.frame = o.frame;
    if (o.camera) Object.assign(S.cam, o.camera);
    if (o.mode !== undefined) S.mode = o.mode;
    if (o.only !== undefined) S.only = o.only;
    render();
  };

  // ---------------------------------------------------------------- the light sphere
  // An orthographic picture of the unit sphere of directions as the camera sees it: x = L.r, y = L.u; the
  // hemisphere towards the camera (L.b >= 0, b = -forward) in front. Dragging puts the light under the pointer
  // on that hemisphere; keys are markers (filled in front, hollow behind); clicking one jumps to it.
  const sphere = $("sr-sphere"), sctx = sphere.getContext("2d");
  const SR = () => sphere.width / 2 - 10;
  function sphereXY(L) {
    const { r, u, f } = camFrame(S.cam), c = sphere.width / 2;
    return [c + SR() * dot(L, r), c - SR() * dot(L, u), -dot(L, f) >= 0];
  }
  api.sphereXY = sphereXY;
  function lightAtSphere(px, py) {
    const { r, u, f } = camFrame(S.cam), c = sphere.width / 2;
    let x = (px - c) / SR(), y = (c - py) / SR();
    const q = Math.hypot(x, y);
    if (q > 1) { x /= q; y /= q; }
    const z = Math.sqrt(Math.max(0, 1 - x * x - y * y));
    return unit(add(add(mul(r, x), mul(u, y)), mul(f, -z)));
  }
  api.lightAtSphere = lightAtSphere;
  const keyMarks = D.keyLights;  // [{name, light, frame}]
  function drawSphere() {
    const w = sphere.width, c = w / 2, R = SR();
    sctx.clearRect(0, 0, w, w);
    sctx.fillStyle = "#20232b"; sctx.beginPath(); sctx.arc(c, c, R, 0, 2 * Math.PI); sctx.fill();
    sctx.strokeStyle = "#555b66"; sctx.lineWidth = 1;
    // the rig's horizon and the meridian through the camera
    const up = D.upAxis, { r } = camFrame(S.cam);
    for (const axis of [up, unit(cross(up, r))]) {
      let first = true;
      const a = Math.abs(axis[0]) < 0.9 ? [1, 0, 0] : [0, 1, 0], e1 = unit(cross(axis, a)), e2 = cross(axis, e1);
      sctx.beginPath();
      for (let i = 0; i <= 96; i++) {
        const t = 2 * Math.PI * i / 96, L = add(mul(e1, Math.cos(t)), mul(e2, Math.sin(t)));
        const [x, y, front] = sphereXY(L);
        if (!front) { first = true; continue; }
        if (first) sctx.moveTo(x, y); else sctx.lineTo(x, y);
        first = false;
      }
      sctx.stroke();
    }
    for (const k of keyMarks) {
      const [x, y, front] = sphereXY(k.light);
      sctx.strokeStyle = "#7fd0ff"; sctx.fillStyle = "#7fd0ff"; sctx.lineWidth = 2;
      sctx.beginPath(); sctx.arc(x, y, 5, 0, 2 * Math.PI); front ? sctx.fill() : sctx.stroke();
    }
    const [x, y, front] = sphereXY(S.light);
    sctx.strokeStyle = "#ffd23f"; sctx.fillStyle = "#ffd23f"; sctx.lineWidth = 2;
    sctx.beginPath(); sctx.arc(x, y, 7, 0, 2 * Math.PI); front ? sctx.fill() : sctx.stroke();
  }
  function keyAt(px, py) {
    for (const k of keyMarks) { const [x, y] = sphereXY(k.light); if (Math.hypot(x - px, y - py) <= 7) return k; }
    return null;
  }
  function goToKey(k) {
    S.light = unit(k.light);
    if (k.frame !== null && k.frame !== undefined && D.drive === "frame") S.frame = k.frame;
    const kf = D.keyframes && D.keyframes.find((f) => f.name === k.name);
    if (kf) S.cam = { position: kf.camera.position.slice(), target: kf.camera.target.slice(), up: unit(kf.camera.up),
      projection: kf.camera.projection || "perspective", fov: kf.camera.fov || 30, ortho: kf.camera.ortho_height || 1 };
    invalidate();
  }
  api.goToKey = (name) => { const k = keyMarks.find((m) => m.name === name); if (k) { goToKey(k); render(); } };
  let sdrag = null;
  const spos = (ev) => { const b = sphere.getBoundingClientRect(); return [(ev.clientX - b.left) * sphere.width / b.width, (ev.clientY - b.top) * sphere.height / b.height]; };
  sphere.addEventListener("pointerdown", (ev) => {
    const [x, y] = spos(ev);
    sdrag = { key: keyAt(x, y), moved: false };
    sphere.setPointerCapture(ev.pointerId);
    if (!sdrag.key) { S.light = lightAtSphere(x, y); invalidate(); }
  });
  sphere.addEventListener("pointermove", (ev) => {
    if (!sdrag) return;
    const [x, y] = spos(ev);
    sdrag.moved = true;
    S.light = lightAtSphere(x, y);
    invalidate();
  });
  sphere.addEventListener("pointerup", () => { if (sdrag && sdrag.key && !sdrag.moved) goToKey(sdrag.key); sdrag = null; });

  // ---------------------------------------------------------------- orbit and zoom
  let drag = null;
  canvas.addEventListener("pointerdown", (ev) => { drag = [ev.clientX, ev.clientY]; canvas.setPointerCapture(ev.pointerId); });
  canvas.addEventListener("pointerup", () => { drag = null; });
  canvas.addEventListener("pointermove", (ev) => {
    if (!drag) return;
    const dx = ev.clientX - drag[0], dy = ev.clientY - drag[1];
    drag = [ev.clientX, ev.clientY];
    const c = S.cam;
    let off = sub(c.position, c.target), up = c.up;
    off = rotate(off, D.upAxis, -dx * 0.01); up = rotate(up, D.upAxis, -dx * 0.01);
    const r = unit(cross(mul(off, -1), up));
    off = rotate(off, r, -dy * 0.01); up = rotate(up, r, -dy * 0.01);
    c.position = add(c.target, off); c.up = unit(up);
    invalidate();
  });
  canvas.addEventListener("wheel", (ev) => {
    ev.preventDefault();
    const s = Math.exp(ev.deltaY * 0.001), c = S.cam;
    if (c.projection === "orthographic") c.ortho *= s;
    else c.position = add(c.target, mul(sub(c.position, c.target), s));
    invalidate();
  }, { passive: false });

  // ---------------------------------------------------------------- controls
  const az = $("sr-az"), el = $("sr-el"), fr = $("sr-frame");
  function syncControls() {
    const [a, e] = anglesFromLight(S.light);
    if (document.activeElement !== az) az.value = a.toFixed(1);
    if (document.activeElement !== el) el.value = e.toFixed(1);
    $("sr-az-v").textContent = a.toFixed(1) + "°";
    $("sr-el-v").textContent = e.toFixed(1) + "°";
    $("sr-light-v").textContent = S.light.map((x) => x.toFixed(3)).join(", ");
    if (D.frames) { if (document.activeElement !== fr) fr.value = S.frame; $("sr-frame-v").textContent = (+S.frame).toFixed(2); }
  }
  const fromSliders = () => { S.light = lightFromAngles(+az.value, +el.value); invalidate(); };
  az.addEventListener("input", fromSliders);
  el.addEventListener("input", fromSliders);
  if (D.frames) {
    fr.min = D.frames[0]; fr.max = D.frames[1]; fr.step = "any";
    fr.addEventListener("input", () => { S.frame = +fr.value; invalidate(); });
  } else $("sr-frame-row").style.display = "none";
  const modeSel = $("sr-mode");
  D.edits.forEach((e, i) => { const o = document.createElement("option"); o.value = "edit:" + i; o.textContent = "edit alone: " + e.name; modeSel.appendChild(o); });
  modeSel.value = S.mode === 2 ? "edit:" + S.only : S.mode === 1 ? "plain" : "rig";
  modeSel.addEventListener("change", () => {
    const v = modeSel.value;
    if (v === "plain") S.mode = 1; else if (v === "rig") S.mode = 0; else { S.mode = 2; S.only = +v.slice(5); }
    invalidate();
  });
  $("sr-locators").checked = S.locators;
  $("sr-locators").addEventListener("change", (ev) => { S.locators = ev.target.checked; invalidate(); });
  $("sr-influence").checked = S.influence;
  $("sr-influence").addEventListener("change", (ev) => { S.influence = ev.target.checked; invalidate(); });
  if (D.keyframes && D.keyframes.length) {
    const list = $("sr-keys");
    for (const k of D.keyframes) {
      const b = document.createElement("button"); b.textContent = k.name; b.className = "sr-key";
      b.addEventListener("click", () => api.goToKey(k.name));
      list.appendChild(b);
    }
    $("sr-painting-on").addEventListener("change", (ev) => { S.overlay = ev.target.checked; invalidate(); });
    $("sr-painting-op").addEventListener("input", (ev) => { S.overlayOpacity = +ev.target.value; invalidate(); });
  } else $("sr-job").style.display = "none";
  if (!floatTargets) $("sr-locators-row").title = "locators need float render targets (EXT_color_buffer_float)";
  if (D.toon.cast_shadows) $("sr-note").textContent = "This rig casts shadows; the viewer does not trace them (D = n·L everywhere).";

  // play: the light through the keys in turn (slerp, 1.5 s a key), or the frame through the keyed range
  let playT0 = 0;
  function play(now) {
    if (!S.playing) return;
    const t = Math.max(0, now - playT0) / 1500;  // a frame's time stamp may precede the click
    if (D.drive === "frame") {
      const span = D.frames[1] - D.frames[0], n = Math.max(1, keyMarks.length - 1);
      S.frame = D.frames[0] + span * ((t / n) % 1);
    } else if (keyMarks.length > 1) {
      const n = keyMarks.length, i = Math.floor(t) % n, s = t - Math.floor(t);
      S.light = slerp(unit(keyMarks[i].light), unit(keyMarks[(i + 1) % n].light), s);
    }
    render();
    requestAnimationFrame(play);
  }
  $("sr-play").addEventListener("click", () => {
    S.playing = !S.playing;
    $("sr-play").textContent = S.playing ? "❚❚ pause" : "▶ play";
    if (S.playing) { playT0 = performance.now(); requestAnimationFrame(play); }
  });
  window.addEventListener("message", (ev) => { if (ev.data && ev.data.shadingrigKey) api.goToKey(ev.data.shadingrigKey); });
  window.addEventListener("resize", () => { resize(); invalidate(); });

  marks.uploaded = performance.now();
  resize();
  render();
  gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, new Uint8Array(4));  // waits for the first frame
  marks.drawn = performance.now();
  api.marks = marks;
  api.ready = true;
  api.loadMs = performance.now();
  document.body.dataset.state = "ready";
})();

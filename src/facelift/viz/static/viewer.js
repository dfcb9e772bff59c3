(function () {
"use strict";
function $(id) { return document.getElementById(id); }
function esc(t) {  // text -> HTML: names from the data never become markup
  return String(t).replace(/[&<>"']/g, function (c) { return { "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]; });
}
function fail(msg) {
  var s = $("status"); s.textContent = msg; s.className = "overlay error"; s.style.display = "";
  console.error("facelift viewer: " + msg);
}
var D = JSON.parse($("facelift-data").textContent);
var canvas = $("gl");
var gl = canvas.getContext("webgl2", { antialias: false, alpha: true, premultipliedAlpha: true });
if (!gl) { fail("this viewer needs WebGL 2: enable hardware acceleration or use a current browser"); return; }

// ------------------------------------------------------------------ data
var TYPES = { f4: Float32Array, u4: Uint32Array, u2: Uint16Array, i1: Int8Array };
function decode(o) {
  if (!o) return null;
  var s = atob(o.b64), n = s.length, u = new Uint8Array(n);
  for (var i = 0; i < n; i++) u[i] = s.charCodeAt(i);
  return new TYPES[o.dtype](u.buffer);
}
function hexRGB(h) { h = h.replace("#", ""); return [parseInt(h.substr(0, 2), 16), parseInt(h.substr(2, 2), 16), parseInt(h.substr(4, 2), 16)]; }
var KIND_RGB = D.kinds.colors.map(hexRGB);
var LUT = [];
if (D.error) for (var t = 0; t < D.error.lut.length; t += 6) LUT.push(hexRGB(D.error.lut.substr(t, 6)));
var NONE_RGB = D.error ? hexRGB(D.error.none_color) : [154, 160, 166];

function loadMesh(b) {
  if (!b) return null;
  var n = b.n, m = b.m, V = decode(b.V), F = decode(b.F), kind = decode(b.kind), err = decode(b.err);
  var X = V.subarray(0, n), Y = V.subarray(n, 2 * n), Z = V.subarray(2 * n, 3 * n);
  var I = F.subarray(0, m), J = F.subarray(m, 2 * m), K = F.subarray(2 * m, 3 * m);
  // area-weighted vertex normals
  var N = new Float32Array(3 * n);
  for (var f = 0; f < m; f++) {
    var a = I[f], bb = J[f], c = K[f];
    var ux = X[bb] - X[a], uy = Y[bb] - Y[a], uz = Z[bb] - Z[a], vx = X[c] - X[a], vy = Y[c] - Y[a], vz = Z[c] - Z[a];
    var cx = uy * vz - uz * vy, cy = uz * vx - ux * vz, cz = ux * vy - uy * vx;
    N[3 * a] += cx; N[3 * a + 1] += cy; N[3 * a + 2] += cz;
    N[3 * bb] += cx; N[3 * bb + 1] += cy; N[3 * bb + 2] += cz;
    N[3 * c] += cx; N[3 * c + 1] += cy; N[3 * c + 2] += cz;
  }
  // unshared corners: per-face colours and barycentrics need them
  var pos = new Float32Array(9 * m), nrm = new Float32Array(9 * m), bary = new Uint8Array(9 * m);
  var colR = new Uint8Array(9 * m), colE = err ? new Uint8Array(9 * m) : null;
  var L = LUT.length - 1, hi = D.error ? D.error.max_mm : 1;
  for (var g = 0; g < m; g++) {
    var kc = kind ? KIND_RGB[kind[g]] : KIND_RGB[0];
    var corners = [I[g], J[g], K[g]];
    for (var q = 0; q < 3; q++) {
      var v = corners[q], o = 9 * g + 3 * q;
      pos[o] = X[v]; pos[o + 1] = Y[v]; pos[o + 2] = Z[v];
      var nx = N[3 * v], ny = N[3 * v + 1], nz = N[3 * v + 2], l = Math.sqrt(nx * nx + ny * ny + nz * nz) || 1;
      nrm[o] = nx / l; nrm[o + 1] = ny / l; nrm[o + 2] = nz / l;
      bary[o + q] = 255;
      colR[o] = kc[0]; colR[o + 1] = kc[1]; colR[o + 2] = kc[2];
      if (colE) {
        var e = err[v], ec = (e === e) ? LUT[Math.round(Math.max(0, Math.min(1, e / hi)) * L)] : NONE_RGB;
        colE[o] = ec[0]; colE[o + 1] = ec[1]; colE[o + 2] = ec[2];
      }
    }
  }
  return { n: n, m: m, mFull: b.m_full || 0, X: X, Y: Y, Z: Z, I: I, J: J, K: K, kind: kind, err: err, kindCounts: b.kind_counts || null,
           errStats: b.err_stats || null, pos: pos, nrm: nrm, bary: bary, colR: colR, colE: colE };
}
var M = { after: loadMesh(D.after), before: loadMesh(D.before) };
// texture (textured runs): per face-corner UVs in face order, the same order as the unshared corners above
var TEX = D.texture && D.texture.uv ? D.texture : null;
if (TEX && M.after) M.after.uv = decode(TEX.uv);
var texReady = false, texObj = null;
var CP = null;
if (D.cps) {
  var cx_ = decode(D.cps.X), cn_ = decode(D.cps.N), nc = D.cps.names.length;
  CP = { names: D.cps.names, mm: D.cps.xyz_mm, n: nc, X: [], N: [], pos: new Float32Array(3 * nc), nrm: new Float32Array(3 * nc) };
  for (var p = 0; p < nc; p++) {
    CP.X.push([cx_[p], cx_[nc + p], cx_[2 * nc + p]]); CP.N.push([cn_[p], cn_[nc + p], cn_[2 * nc + p]]);
    for (var k = 0; k < 3; k++) { CP.pos[3 * p + k] = cx_[k * nc + p]; CP.nrm[3 * p + k] = cn_[k * nc + p]; }
  }
}
var hasError = !!(D.error && ((M.after && M.after.err) || (M.before && M.before.err)));
var state = { mesh: "after", color: TEX ? "texture" : "regions", wire: false, cps: !!CP, labels: false };

// ------------------------------------------------------------------ GL
function shader(type, src) {
  var s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s);
  if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
  return s;
}
function program(vs, fs, attribs) {
  var p = gl.createProgram();
  gl.attachShader(p, shader(gl.VERTEX_SHADER, vs)); gl.attachShader(p, shader(gl.FRAGMENT_SHADER, fs));
  attribs.forEach(function (a, i) { gl.bindAttribLocation(p, i, a); });
  gl.linkProgram(p);
  if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
  var u = {}, nu = gl.getProgramParameter(p, gl.ACTIVE_UNIFORMS);
  for (var i = 0; i < nu; i++) { var info = gl.getActiveUniform(p, i); u[info.name] = gl.getUniformLocation(p, info.name); }
  return { p: p, u: u };
}
var MESH_VS = "#version 300 es\n" +
  "uniform mat4 uView, uProj;\n" +
  "in vec3 aPos; in vec3 aNrm; in vec3 aCol; in vec3 aBary; in vec2 aUV;\n" +
  "out vec3 vNrm; out vec3 vCol; out vec3 vBary; out vec3 vEye; out vec2 vUV;\n" +
  "void main() { vec4 e = uView * vec4(aPos, 1.0); vEye = e.xyz; vNrm = mat3(uView) * aNrm;\n" +
  "  vCol = aCol; vBary = aBary; vUV = aUV; gl_Position = uProj * e; }\n";
var MESH_FS = "#version 300 es\nprecision highp float;\n" +
  "uniform int uWire; uniform vec3 uWireCol; uniform int uTex; uniform sampler2D uImg;\n" +
  "in vec3 vNrm; in vec3 vCol; in vec3 vBary; in vec3 vEye; in vec2 vUV; out vec4 o;\n" +
  "void main() {\n" +
  "  vec3 n = normalize(vNrm), v = normalize(-vEye);\n" +
  "  if (dot(n, v) < 0.0) n = -n;\n" +
  "  vec3 L1 = normalize(vec3(-0.45, 0.6, 1.0)), L2 = normalize(vec3(0.7, -0.15, 0.5));\n" +
  "  float d = 0.68 * max(dot(n, L1), 0.0) + 0.22 * max(dot(n, L2), 0.0);\n" +
  "  float s = 0.10 * pow(max(dot(n, normalize(L1 + v)), 0.0), 48.0);\n" +
  "  vec3 c = vCol * (0.30 + d) + vec3(s);\n" +
  "  if (uTex == 1) c = texture(uImg, vUV).rgb * (0.55 + 0.6 * d);  // the photographs' light, softly shaded\n" +
  "  if (uWire == 1) {\n" +
  "    vec3 w = fwidth(vBary); vec3 a = smoothstep(vec3(0.0), 1.3 * w, vBary);\n" +
  "    float edge = 1.0 - min(min(a.x, a.y), a.z);\n" +
  "    c = mix(c, uWireCol, 0.8 * edge);\n" +
  "  }\n" +
  "  o = vec4(clamp(c, 0.0, 1.0), 1.0);\n" +
  "}\n";
var PICK_VS = "#version 300 es\nuniform mat4 uView, uProj; in vec3 aPos; flat out int vId;\n" +
  "void main() { vId = gl_VertexID / 3; gl_Position = uProj * uView * vec4(aPos, 1.0); }\n";
var PICK_FS = "#version 300 es\nprecision highp float; flat in int vId; out vec4 o;\n" +
  "void main() { o = vec4(float(vId & 255), float((vId >> 8) & 255), float((vId >> 16) & 255), 255.0) / 255.0; }\n";
// CP markers: depth-tested against the mesh, pulled towards the eye by uBias metres (not a depth-buffer
// fraction: with a near plane close to the eye that let markers show through the head), and dropped
// (moved out of the clip volume) when their surface normal faces away from the eye
var CP_VS = "#version 300 es\nuniform mat4 uView, uProj; uniform vec3 uEye; uniform float uSize, uBias; uniform int uHot;\n" +
  "in vec3 aPos; in vec3 aNrm; flat out int vHot;\n" +
  "void main() { vHot = gl_VertexID == uHot ? 1 : 0; vec4 e = uView * vec4(aPos, 1.0);\n" +
  "  e.xyz += normalize(-e.xyz) * uBias; gl_Position = uProj * e;\n" +
  "  if (dot(aNrm, uEye - aPos) <= 0.0) gl_Position = vec4(0.0, 0.0, 2.0, 1.0);\n" +
  "  gl_PointSize = uSize * (vHot == 1 ? 1.5 : 1.0); }\n";
var CP_FS = "#version 300 es\nprecision highp float; flat in int vHot; out vec4 o;\n" +
  "void main() { vec2 q = 2.0 * gl_PointCoord - 1.0; float r = length(q); if (r > 1.0) discard;\n" +
  "  vec3 red = vHot == 1 ? vec3(1.0, 0.78, 0.1) : vec3(0.91, 0.22, 0.31);\n" +
  "  o = vec4(r > 0.62 ? vec3(1.0) : red, 1.0); }\n";

var progMesh, progPick, progCP;
try {
  progMesh = program(MESH_VS, MESH_FS, ["aPos", "aNrm", "aCol", "aBary", "aUV"]);
  progPick = program(PICK_VS, PICK_FS, ["aPos"]);
  progCP = program(CP_VS, CP_FS, ["aPos", "aNrm"]);
} catch (e) { fail("cannot compile the shaders: " + e.message); return; }

function buffer(data) { var b = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, b); gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW); return b; }
function vao(attrs) {
  var a = gl.createVertexArray(); gl.bindVertexArray(a);
  attrs.forEach(function (s, i) {
    if (!s) return;
    gl.bindBuffer(gl.ARRAY_BUFFER, s.buf); gl.enableVertexAttribArray(i);
    gl.vertexAttribPointer(i, s.size || 3, s.type, s.norm, 0, 0);
  });
  gl.bindVertexArray(null);
  return a;
}
["after", "before"].forEach(function (key) {
  var m = M[key];
  if (!m) return;
  var P = { buf: buffer(m.pos), type: gl.FLOAT, norm: false }, Nn = { buf: buffer(m.nrm), type: gl.FLOAT, norm: false };
  var B = { buf: buffer(m.bary), type: gl.UNSIGNED_BYTE, norm: true };
  m.vaoR = vao([P, Nn, { buf: buffer(m.colR), type: gl.UNSIGNED_BYTE, norm: true }, B]);
  m.vaoE = m.colE ? vao([P, Nn, { buf: buffer(m.colE), type: gl.UNSIGNED_BYTE, norm: true }, B]) : null;
  m.vaoP = vao([P]);
  m.bufP = P.buf; m.bufN = Nn.buf;  // the expressions' sliders rewrite them
  m.vaoT = m.uv ? vao([P, Nn, null, B, { buf: buffer(m.uv), type: gl.UNSIGNED_SHORT, norm: true, size: 2 }]) : null;
  m.pos = m.nrm = m.bary = m.colR = m.colE = m.uv = null;  // on the GPU now
});
if (TEX) {  // the atlas: a JPEG data URI, decoded by the browser, then uploaded once (v up: flip rows)
  var texImg = new Image();
  texImg.onload = function () {
    texObj = gl.createTexture(); gl.bindTexture(gl.TEXTURE_2D, texObj);
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, true);
    gl.texImage2D(gl.TEXTURE_2D, 0, gl.RGB8, gl.RGB, gl.UNSIGNED_BYTE, texImg);
    gl.pixelStorei(gl.UNPACK_FLIP_Y_WEBGL, false);
    gl.generateMipmap(gl.TEXTURE_2D);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MIN_FILTER, gl.LINEAR_MIPMAP_LINEAR);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_MAG_FILTER, gl.LINEAR);
    gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_S, gl.CLAMP_TO_EDGE); gl.texParameteri(gl.TEXTURE_2D, gl.TEXTURE_WRAP_T, gl.CLAMP_TO_EDGE);
    texReady = true; document.body.dataset.texture = "ready"; sync(); touched();
  };
  texImg.onerror = function () { document.body.dataset.texture = "error"; fail("cannot decode the texture image"); };
  texImg.src = TEX.jpeg;
}
var cpVao = CP ? vao([{ buf: buffer(CP.pos), type: gl.FLOAT, norm: false }, { buf: buffer(CP.nrm), type: gl.FLOAT, norm: false }]) : null;

// ------------------------------------------------------------------ camera (turntable about "up")
function sub3(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
function add3(a, b) { return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]; }
function scale3(a, s) { return [a[0] * s, a[1] * s, a[2] * s]; }
function dot3(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
function cross3(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
function unit3(a) { var l = Math.sqrt(dot3(a, a)) || 1; return scale3(a, 1 / l); }
var UP = unit3(D.up), FRONT = unit3(D.front), SIDE = cross3(UP, FRONT);
var FOV = D.fov_deg * Math.PI / 180, R = D.scene.radius;
var cam = {};
function setCamera(which) {
  var c = D.cameras[which];
  cam = { target: c.target.slice(), dist: c.dist, az: c.azimuth * Math.PI / 180, el: c.elevation * Math.PI / 180 };
  redraw();
}
function camDir() {
  var ce = Math.cos(cam.el);
  return add3(add3(scale3(FRONT, ce * Math.cos(cam.az)), scale3(SIDE, ce * Math.sin(cam.az))), scale3(UP, Math.sin(cam.el)));
}
function eyePos() { return add3(cam.target, scale3(camDir(), cam.dist)); }
function basis() {  // camera right, up, back (world)
  var z = camDir(), x = unit3(cross3(UP, z)), y = cross3(z, x);
  return [x, y, z];
}
function matrices(w, h) {
  var b = basis(), x = b[0], y = b[1], z = b[2], e = eyePos();
  var view = new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
                               -dot3(x, e), -dot3(y, e), -dot3(z, e), 1]);
  var dc = dot3(sub3(D.scene.center, e), scale3(z, -1));  // depth of the scene centre
  // near plane: the scene's front, or (eye inside the scene's sphere) a twentieth of the distance, at most 1% of
  // the scene radius: a depth range the depth buffer resolves to well under a millimetre on a person
  var near = Math.max(1e-4 * R, dc - 1.5 * R, Math.min(cam.dist * 0.05, 0.01 * R)), far = dc + 1.5 * R;
  var f = 1 / Math.tan(FOV / 2), a = w / h, nf = 1 / (near - far);
  var proj = new Float32Array([f / a, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0]);
  return { view: view, proj: proj, eye: e };
}
function project(mx, p) {  // world -> CSS pixels in the canvas, or null behind the camera
  var v = mx.view, P = mx.proj;
  var ex = v[0] * p[0] + v[4] * p[1] + v[8] * p[2] + v[12], ey = v[1] * p[0] + v[5] * p[1] + v[9] * p[2] + v[13],
      ez = v[2] * p[0] + v[6] * p[1] + v[10] * p[2] + v[14];
  if (ez >= 0) return null;
  var cx = P[0] * ex, cy = P[5] * ey, w = -ez;
  return [(cx / w * 0.5 + 0.5) * canvas.clientWidth, (0.5 - cy / w * 0.5) * canvas.clientHeight];
}

// ------------------------------------------------------------------ drawing
// Frames are drawn on demand into an offscreen target, then blitted to the canvas.  On a software
// renderer (SwiftShader, llvmpipe) a frame while the user drags is drawn at half resolution without
// multisampling (a few fps instead of one), and the full-quality frame (4x MSAA) follows when the
// pointer rests.
var dbg = gl.getExtension("WEBGL_debug_renderer_info");
var RENDERER = String(gl.getParameter(dbg ? dbg.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
var SOFTWARE = /swiftshader|llvmpipe|softpipe|software|basic render/i.test(RENDERER);
var SAMPLES = Math.min(4, gl.getParameter(gl.MAX_SAMPLES) || 0);
var frames = 0, pending = false, hot = -1, lastMx = null, lastInput = 0, settleTimer = null;
function redraw() { if (!pending) { pending = true; requestAnimationFrame(draw); } }
function touched() {  // called on every orbit / pan / zoom step and toggle
  lastInput = performance.now();
  redraw();
}
function resize() {
  var dpr = Math.min(window.devicePixelRatio || 1, 2);
  var w = Math.max(1, Math.round(canvas.clientWidth * dpr)), h = Math.max(1, Math.round(canvas.clientHeight * dpr));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  return dpr;
}
var targets = {};
function target(key, w, h, samples) {
  var t = targets[key];
  if (t && t.w === w && t.h === h) return t;
  if (t) { gl.deleteFramebuffer(t.fbo); gl.deleteRenderbuffer(t.c); gl.deleteRenderbuffer(t.d); }
  var fbo = gl.createFramebuffer(); gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
  function rb(fmt, att) {
    var r = gl.createRenderbuffer(); gl.bindRenderbuffer(gl.RENDERBUFFER, r);
    if (samples > 1) gl.renderbufferStorageMultisample(gl.RENDERBUFFER, samples, fmt, w, h);
    else gl.renderbufferStorage(gl.RENDERBUFFER, fmt, w, h);
    gl.framebufferRenderbuffer(gl.FRAMEBUFFER, att, gl.RENDERBUFFER, r);
    return r;
  }
  t = targets[key] = { fbo: fbo, c: rb(gl.RGBA8, gl.COLOR_ATTACHMENT0), d: rb(gl.DEPTH_COMPONENT24, gl.DEPTH_ATTACHMENT), w: w, h: h };
  gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  return t;
}
function surfaceMode() {
  var m = M[state.mesh];
  if (state.color === "texture" && m.vaoT && texReady) return "texture";
  return state.color === "error" && m.vaoE ? "error" : "regions";
}
function draw() {
  pending = false;
  var dpr = resize(), W = canvas.width, H = canvas.height, mesh = M[state.mesh];
  // quality: 0 half resolution (dragging), 1 full resolution, 2 full resolution with multisampling
  var since = performance.now() - lastInput, level = 2;
  if (SOFTWARE) {
    level = drag || since < 200 ? 0 : since < 700 ? 1 : 2;
    clearTimeout(settleTimer);
    if (level < 2) settleTimer = setTimeout(redraw, (level === 0 ? 220 : 720) - since);
  }
  var fast = level === 0;
  var w = fast ? Math.max(1, Math.round(W / (2 * dpr))) : W, h = fast ? Math.max(1, Math.round(H / (2 * dpr))) : H;
  var tg = target("q" + level, w, h, level === 2 ? SAMPLES : 0);
  var mx = matrices(W, H); lastMx = mx;
  gl.bindFramebuffer(gl.FRAMEBUFFER, tg.fbo);
  gl.viewport(0, 0, w, h);
  gl.clearColor(0, 0, 0, 0); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
  gl.enable(gl.DEPTH_TEST); gl.depthFunc(gl.LEQUAL); gl.disable(gl.CULL_FACE);
  gl.useProgram(progMesh.p);
  gl.uniformMatrix4fv(progMesh.u.uView, false, mx.view); gl.uniformMatrix4fv(progMesh.u.uProj, false, mx.proj);
  gl.uniform1i(progMesh.u.uWire, state.wire ? 1 : 0); gl.uniform3f(progMesh.u.uWireCol, 0.12, 0.14, 0.17);
  var mode = surfaceMode();
  gl.uniform1i(progMesh.u.uTex, mode === "texture" ? 1 : 0);
  if (mode === "texture") { gl.activeTexture(gl.TEXTURE0); gl.bindTexture(gl.TEXTURE_2D, texObj); gl.uniform1i(progMesh.u.uImg, 0); }
  gl.bindVertexArray(mode === "error" ? mesh.vaoE : mode === "texture" ? mesh.vaoT : mesh.vaoR);
  gl.drawArrays(gl.TRIANGLES, 0, 3 * mesh.m);
  if (CP && state.cps) {
    gl.useProgram(progCP.p);
    gl.uniformMatrix4fv(progCP.u.uView, false, mx.view); gl.uniformMatrix4fv(progCP.u.uProj, false, mx.proj);
    gl.uniform1f(progCP.u.uSize, 10 * dpr * w / W); gl.uniform1i(progCP.u.uHot, hot);
    gl.uniform3f(progCP.u.uEye, mx.eye[0], mx.eye[1], mx.eye[2]); gl.uniform1f(progCP.u.uBias, D.cps.bias_m || 0.002);
    gl.bindVertexArray(cpVao); gl.drawArrays(gl.POINTS, 0, CP.n);
  }
  gl.bindVertexArray(null);
  gl.bindFramebuffer(gl.READ_FRAMEBUFFER, tg.fbo); gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, null);
  gl.clearColor(0, 0, 0, 0); gl.clear(gl.COLOR_BUFFER_BIT);
  gl.blitFramebuffer(0, 0, w, h, 0, 0, W, H, gl.COLOR_BUFFER_BIT, fast ? gl.LINEAR : gl.NEAREST);
  gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);
  placeLabels(mx);
  frames++;
  document.body.dataset.frame = String(frames);
  document.body.dataset.quality = ["fast", "preview", "full"][level];
}
function facing(mx, i) { return dot3(CP.N[i], sub3(mx.eye, CP.X[i])) > 0; }
var labelEls = [];
function placeLabels(mx) {
  var box = $("labels");
  if (!CP) return;
  if (!labelEls.length) CP.names.forEach(function (n) { var s = document.createElement("span"); s.textContent = n; box.appendChild(s); labelEls.push(s); });
  var on = state.labels && state.cps;
  for (var i = 0; i < CP.n; i++) {
    var s = labelEls[i], p = on && facing(mx, i) ? project(mx, CP.X[i]) : null;
    if (!p) { s.style.display = "none"; continue; }
    s.style.display = ""; s.style.left = p[0] + "px"; s.style.top = p[1] + "px";
  }
}

// picking: the triangle under a pixel (ids in an offscreen colour buffer, one scissored pixel)
var pickFbo = null, pickW = 0, pickH = 0;
function pickTriangle(xCss, yCss) {
  var W = canvas.width, H = canvas.height, mesh = M[state.mesh], dpr = W / canvas.clientWidth;
  if (!pickFbo || pickW !== W || pickH !== H) {
    if (pickFbo) gl.deleteFramebuffer(pickFbo);
    pickFbo = gl.createFramebuffer(); gl.bindFramebuffer(gl.FRAMEBUFFER, pickFbo);
    var c = gl.createRenderbuffer(); gl.bindRenderbuffer(gl.RENDERBUFFER, c); gl.renderbufferStorage(gl.RENDERBUFFER, gl.RGBA8, W, H);
    gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.RENDERBUFFER, c);
    var d = gl.createRenderbuffer(); gl.bindRenderbuffer(gl.RENDERBUFFER, d); gl.renderbufferStorage(gl.RENDERBUFFER, gl.DEPTH_COMPONENT24, W, H);
    gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, d);
    pickW = W; pickH = H;
  }
  var px = Math.floor(xCss * dpr), py = Math.floor(H - 1 - yCss * dpr);
  if (px < 0 || py < 0 || px >= W || py >= H) return -1;
  var mx = matrices(W, H);
  gl.bindFramebuffer(gl.FRAMEBUFFER, pickFbo); gl.viewport(0, 0, W, H);
  gl.enable(gl.SCISSOR_TEST); gl.scissor(px, py, 1, 1);
  gl.clearColor(0, 0, 0, 0); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
  gl.enable(gl.DEPTH_TEST);
  gl.useProgram(progPick.p);
  gl.uniformMatrix4fv(progPick.u.uView, false, mx.view); gl.uniformMatrix4fv(progPick.u.uProj, false, mx.proj);
  gl.bindVertexArray(mesh.vaoP); gl.drawArrays(gl.TRIANGLES, 0, 3 * mesh.m); gl.bindVertexArray(null);
  var px4 = new Uint8Array(4); gl.readPixels(px, py, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px4);
  gl.disable(gl.SCISSOR_TEST); gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  return px4[3] ? px4[0] + (px4[1] << 8) + (px4[2] << 16) : -1;
}

// ------------------------------------------------------------------ interaction
var drag = null;
canvas.addEventListener("contextmenu", function (e) { e.preventDefault(); });
canvas.addEventListener("pointerdown", function (e) {
  drag = { x: e.clientX, y: e.clientY, pan: e.button === 2 || e.button === 1 || e.shiftKey, moved: false };
  canvas.setPointerCapture(e.pointerId); canvas.classList.add("dragging"); hideTip();
});
canvas.addEventListener("pointerup", function (e) { drag = null; canvas.classList.remove("dragging"); touched(); });
canvas.addEventListener("pointermove", function (e) {
  var r = canvas.getBoundingClientRect(), x = e.clientX - r.left, y = e.clientY - r.top;
  if (!drag) { hover(x, y); return; }
  var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
  drag.x = e.clientX; drag.y = e.clientY; drag.moved = true;
  if (drag.pan) {
    var b = basis(), s = 2 * cam.dist * Math.tan(FOV / 2) / canvas.clientHeight;
    cam.target = add3(cam.target, add3(scale3(b[0], -dx * s), scale3(b[1], dy * s)));
  } else {
    cam.az -= dx * 0.008;
    cam.el = Math.max(-1.5, Math.min(1.5, cam.el + dy * 0.008));
  }
  touched();
});
canvas.addEventListener("wheel", function (e) {
  e.preventDefault();
  var k = e.deltaMode === 1 ? 0.05 : 0.0015;
  cam.dist = Math.max(0.005 * R, Math.min(20 * R, cam.dist * Math.exp(e.deltaY * k)));
  hideTip(); touched();
}, { passive: false });
canvas.addEventListener("dblclick", function (e) {
  var r = canvas.getBoundingClientRect(), x = e.clientX - r.left, y = e.clientY - r.top, t = pickTriangle(x, y);
  if (t < 0) return;
  var c = centroid(M[state.mesh], t);  // centre the orbit on the picked triangle
  cam.target = c; touched();
});
canvas.addEventListener("pointerleave", hideTip);
function centroid(m, t) {
  var a = m.I[t], b = m.J[t], c = m.K[t];
  return [(m.X[a] + m.X[b] + m.X[c]) / 3, (m.Y[a] + m.Y[b] + m.Y[c]) / 3, (m.Z[a] + m.Z[b] + m.Z[c]) / 3];
}
var tip = $("tip"), hoverTimer = null;
function hideTip() { tip.style.display = "none"; if (hot !== -1) { hot = -1; redraw(); } }
function showTip(x, y, html, cls) {
  tip.innerHTML = html; tip.className = "overlay " + (cls || ""); tip.style.display = "block";
  var w = canvas.clientWidth, tw = tip.offsetWidth;
  tip.style.left = Math.min(x + 14, w - tw - 6) + "px"; tip.style.top = Math.max(y - 34, 4) + "px";
}
function nearestCP(x, y) {
  if (!CP || !state.cps || !lastMx) return -1;
  var best = -1, bd = 11 * 11;
  for (var i = 0; i < CP.n; i++) {
    if (!facing(lastMx, i)) continue;
    var p = project(lastMx, CP.X[i]); if (!p) continue;
    var d = (p[0] - x) * (p[0] - x) + (p[1] - y) * (p[1] - y);
    if (d < bd) { bd = d; best = i; }
  }
  return best;
}
function hover(x, y) {
  var i = nearestCP(x, y);
  if (i >= 0) {
    var mm = CP.mm[i];
    showTip(x, y, "<b>" + esc(CP.names[i]) + "</b><div class='sub'>" + mm[0].toFixed(1) + ", " + mm[1].toFixed(1) + ", " + mm[2].toFixed(1) + " mm</div>", "cp");
    if (hot !== i) { hot = i; redraw(); }
    return;
  }
  if (hot !== -1) { hot = -1; redraw(); }
  tip.style.display = "none";
  clearTimeout(hoverTimer);
  hoverTimer = setTimeout(function () { surfaceTip(x, y); }, 120);  // pick only once the pointer rests
}
function surfaceTip(x, y) {
  if (drag) return;
  var t = pickTriangle(x, y), m = M[state.mesh];
  if (t < 0 || t >= m.m) return;
  var parts = [];
  if (m.kind) parts.push(esc(D.kinds.names[m.kind[t]]));
  if (surfaceMode() === "error") {
    var s = 0, c = 0, vs = [m.I[t], m.J[t], m.K[t]];
    vs.forEach(function (v) { var e = m.err[v]; if (e === e) { s += e; c++; } });
    parts.push(c ? "error " + (s / c).toFixed(2) + " mm" : "no error value");
  }
  if (!parts.length) return;
  showTip(x, y, parts[0] + (parts[1] ? "<div class='sub'>" + parts[1] + "</div>" : "") + "<div class='sub'>triangle " + t + "</div>", "surface");
}

// ------------------------------------------------------------------ chrome
function press(id, on) { var b = $(id); if (b) b.setAttribute("aria-pressed", on ? "true" : "false"); }
function sync() {
  press("btn-after", state.mesh === "after"); press("btn-before", state.mesh === "before");
  press("btn-regions", state.color === "regions"); press("btn-error", state.color === "error");
  press("btn-texture", state.color === "texture");
  press("btn-wire", state.wire); press("btn-cps", state.cps); press("btn-labels", state.labels);
  var m = M[state.mesh], mode = surfaceMode(), html = "";
  if (mode === "regions" && m.kind) {
    html = '<div class="title">Regions</div>';
    D.kinds.names.forEach(function (name, k) {
      var cnt = m.kindCounts ? m.kindCounts[k] : 0;
      html += '<div class="item"><span class="sw" style="background:' + esc(D.kinds.colors[k]) + '"></span>' + esc(name) +
              ' <span class="n">' + cnt.toLocaleString("en-US") + ' tri</span></div>';
    });
  } else if (mode === "texture") {
    html = '<div class="title">Texture from the photographs</div><div class="n">atlas ' + TEX.atlas[0] + ' × ' + TEX.atlas[1] +
           ' texels, shown at ' + TEX.width + ' × ' + TEX.height + '</div>';
  } else if (mode === "error" && m.errStats) {
    var s = m.errStats;
    html = '<div class="title">' + (state.mesh === "before" ? "Input body" : "Result") + ': error to ground truth</div>' +
           '<div>mean ' + s.mean.toFixed(2) + ' mm · p95 ' + s.p95.toFixed(2) + ' mm · max ' + s.max.toFixed(2) + ' mm</div>';
  } else {
    html = '<div class="title">' + (state.mesh === "before" ? "Input body" : "Result") + '</div>' +
           (state.color === "error" ? '<div class="n">no error values for this mesh</div>' :
            state.color === "texture" ? '<div class="n">' + (TEX && !texReady ? "loading the texture…" : "no texture for this mesh") + '</div>' : "");
  }
  $("legend").innerHTML = html;
  $("colorbar").style.display = mode === "error" ? "flex" : "none";
  $("stats").textContent = (state.mesh === "before" ? "input body: " : "result: ") + (m.mFull ?
    m.mFull.toLocaleString("en-US") + " triangles, shown " + m.m.toLocaleString("en-US") + " (coarsened away from the face)" :
    m.n.toLocaleString("en-US") + " vertices · " + m.m.toLocaleString("en-US") + " triangles") +
    (CP ? " · " + CP.n + " control points" : "");
  document.body.dataset.state = JSON.stringify(state);
}
function set(changes) {
  Object.keys(changes).forEach(function (k) { state[k] = changes[k]; });
  if (state.mesh === "before" && !M.before) state.mesh = "after";
  if (!CP) { state.cps = false; state.labels = false; }
  if (state.labels) state.cps = true;
  hideTip(); sync(); touched();
}
function bind(id, fn) { var b = $(id); b.addEventListener("click", function () { if (!b.disabled) set(fn()); }); }
bind("btn-after", function () { return { mesh: "after" }; });
bind("btn-before", function () { return { mesh: "before" }; });
bind("btn-regions", function () { return { color: "regions" }; });
bind("btn-error", function () { return { color: "error" }; });
bind("btn-texture", function () { return { color: "texture" }; });
bind("btn-wire", function () { return { wire: !state.wire }; });
bind("btn-cps", function () { return { cps: !state.cps, labels: state.cps ? false : state.labels }; });
bind("btn-labels", function () { return { labels: !state.labels }; });
$("btn-view-face").addEventListener("click", function () { setCamera("face"); });
$("btn-view-body").addEventListener("click", function () { setCamera("body"); });
window.addEventListener("keydown", function (e) {
  if (e.ctrlKey || e.metaKey || e.altKey) return;
  var k = e.key.toLowerCase();
  if (k === "b" && M.before) set({ mesh: state.mesh === "after" ? "before" : "after" });
  else if (k === "w") set({ wire: !state.wire });
  else if (k === "e" && hasError) set({ color: state.color === "error" ? "regions" : "error" });
  else if (k === "t" && TEX) set({ color: state.color === "texture" ? "regions" : "texture" });
  else if (k === "c" && CP) set({ cps: !state.cps, labels: false });
  else if (k === "n" && CP) set({ labels: !state.labels });
  else if (k === "f") setCamera("face");
  else if (k === "a") setCamera("body");
});
if (!M.before) { $("btn-before").disabled = true; $("btn-before").title = "no input body in this run"; }
if (!hasError) { $("btn-error").disabled = true; $("btn-error").title = "no ground truth: run `facelift eval` to get error maps"; }
if (!TEX) {
  $("btn-texture").disabled = true;
  $("btn-texture").title = D.texture && D.texture.dropped ? "texture not shown: " + D.texture.dropped :
                           "not textured: run `facelift texture OUTDIR` (or `facelift run ... --texture`)";
}
if (!CP) { $("btn-cps").disabled = true; $("btn-labels").disabled = true; }
if (D.error) {
  var stops = LUT.map(function (c, i) { return "rgb(" + c.join(",") + ") " + (100 * i / (LUT.length - 1)).toFixed(1) + "%"; });
  document.querySelector("#colorbar .bar").style.background = "linear-gradient(to top, " + stops.join(", ") + ")";
  var ticks = document.querySelector("#colorbar .ticks"), hi = D.error.max_mm, tv = D.error.ticks;
  tv.forEach(function (val, q) {
    var s = document.createElement("span"); s.style.top = (100 * (1 - val / hi)) + "%";
    s.textContent = String(+val.toFixed(3)) + (q === tv.length - 1 ? "+" : "");
    ticks.appendChild(s);
  });
}
if (window.ResizeObserver) new ResizeObserver(redraw).observe(canvas); else window.addEventListener("resize", redraw);

// ------------------------------------------------------------------ expressions (issue 15): blendshape sliders
// D.morphs (facelift.viz.viewer.morph_block): every target's sparse deltas; a slider's weight w_t poses the
// result as V + sum_t w_t D_t, its corner positions and normals rewritten on the GPU.
var MORPH = null;
function setupMorphs() {
  var mb = D.morphs, m = M.after;
  if (!mb || !mb.names || !m) return;
  var idx = decode(mb.index), del = decode(mb.delta), off = 0, T = {};
  mb.names.forEach(function (name, t) {
    var k = mb.count[t];
    T[name] = { I: idx.subarray(off, off + k), D: del.subarray(3 * off, 3 * (off + k)), w: 0 };
    off += k;
  });
  MORPH = { T: T, names: mb.names, X0: Float32Array.from(m.X), Y0: Float32Array.from(m.Y), Z0: Float32Array.from(m.Z) };
  var box = document.createElement("div"); box.id = "morphs"; box.className = "overlay";
  function row(name) {
    var l = document.createElement("label"), s = document.createElement("span"), r = document.createElement("input"), v = document.createElement("output");
    s.textContent = name; r.type = "range"; r.min = "0"; r.max = "1"; r.step = "0.01"; r.value = "0"; r.dataset.morph = name;
    v.textContent = "0.00";
    r.addEventListener("input", function () { v.textContent = (+r.value).toFixed(2); setMorph(name, +r.value); });
    l.appendChild(s); l.appendChild(r); l.appendChild(v); return l;
  }
  var head = document.createElement("div"); head.className = "title"; head.textContent = "Expressions";
  var reset = document.createElement("button"); reset.className = "toggle"; reset.id = "btn-morph-reset"; reset.textContent = "neutral";
  reset.addEventListener("click", function () { resetMorphs(); });
  head.appendChild(reset); box.appendChild(head);
  mb.key.forEach(function (n) { box.appendChild(row(n)); });
  var rest = mb.names.filter(function (n) { return mb.key.indexOf(n) < 0; });
  if (rest.length) {
    var det = document.createElement("details"), sum = document.createElement("summary");
    sum.textContent = "all " + mb.names.length + " ARKit blend shapes"; det.appendChild(sum);
    var list = document.createElement("div"); list.className = "list";
    rest.forEach(function (n) { list.appendChild(row(n)); }); det.appendChild(list); box.appendChild(det);
  }
  $("main").appendChild(box);
}
function morphFrame() {  // once: the faces the targets reach and the rest pose's normals, so a pose rewrites only those
  var m = M.after, n = m.n, I = m.I, J = m.J, K = m.K, X = m.X, Y = m.Y, Z = m.Z, hit = new Uint8Array(n), ring = new Uint8Array(n);
  MORPH.names.forEach(function (k) { var ix = MORPH.T[k].I; for (var i = 0; i < ix.length; i++) hit[ix[i]] = 1; });
  var A = [], R = [], f;
  for (f = 0; f < m.m; f++) if (hit[I[f]] || hit[J[f]] || hit[K[f]]) { A.push(f); ring[I[f]] = ring[J[f]] = ring[K[f]] = 1; }
  for (f = 0; f < m.m; f++) if (ring[I[f]] || ring[J[f]] || ring[K[f]]) R.push(f);
  var N0 = new Float32Array(3 * n), nA = new Float32Array(3 * A.length);
  for (f = 0; f < m.m; f++) faceNormalInto(N0, f, 1, null, 0);
  A.forEach(function (g, q) { faceNormalInto(null, g, 1, nA, 3 * q); });
  MORPH.A = Int32Array.from(A); MORPH.R = Int32Array.from(R); MORPH.N0 = N0; MORPH.nA = nA;
  MORPH.hitList = Int32Array.from(Array.from(hit.keys()).filter(function (v) { return hit[v]; }));
  MORPH.ringList = Int32Array.from(Array.from(ring.keys()).filter(function (v) { return ring[v]; }));
  MORPH.N = Float32Array.from(N0);
}
function faceNormalInto(N, f, sign, out, o) {  // the (area-weighted) normal of face f, added to its corners' sums or written at out[o]
  var m = M.after, X = m.X, Y = m.Y, Z = m.Z, a = m.I[f], b = m.J[f], c = m.K[f];
  var ux = X[b] - X[a], uy = Y[b] - Y[a], uz = Z[b] - Z[a], vx = X[c] - X[a], vy = Y[c] - Y[a], vz = Z[c] - Z[a];
  var cx = sign * (uy * vz - uz * vy), cy = sign * (uz * vx - ux * vz), cz = sign * (ux * vy - uy * vx);
  if (out) { out[o] = cx; out[o + 1] = cy; out[o + 2] = cz; return; }
  N[3 * a] += cx; N[3 * a + 1] += cy; N[3 * a + 2] += cz; N[3 * b] += cx; N[3 * b + 1] += cy; N[3 * b + 2] += cz;
  N[3 * c] += cx; N[3 * c + 1] += cy; N[3 * c + 2] += cz;
}
function poseMorphs() {
  var m = M.after, X = m.X, Y = m.Y, Z = m.Z, I = m.I, J = m.J, K = m.K, i, v;
  if (!MORPH.A) morphFrame();
  var H = MORPH.hitList;
  for (i = 0; i < H.length; i++) { v = H[i]; X[v] = MORPH.X0[v]; Y[v] = MORPH.Y0[v]; Z[v] = MORPH.Z0[v]; }
  MORPH.names.forEach(function (name) {
    var tg = MORPH.T[name], w = tg.w; if (!w) return;
    for (var q = 0; q < tg.I.length; q++) { var u = tg.I[q]; X[u] += w * tg.D[3 * q]; Y[u] += w * tg.D[3 * q + 1]; Z[u] += w * tg.D[3 * q + 2]; }
  });
  // normals: the rest sums, each reached face's rest normal replaced by its posed one
  var N = MORPH.N, N0 = MORPH.N0, RL = MORPH.ringList, A = MORPH.A, nA = MORPH.nA;
  for (i = 0; i < RL.length; i++) { v = RL[i]; N[3 * v] = N0[3 * v]; N[3 * v + 1] = N0[3 * v + 1]; N[3 * v + 2] = N0[3 * v + 2]; }
  for (i = 0; i < A.length; i++) {
    var f = A[i], cs = [I[f], J[f], K[f]];
    for (var r = 0; r < 3; r++) { v = cs[r]; N[3 * v] -= nA[3 * i]; N[3 * v + 1] -= nA[3 * i + 1]; N[3 * v + 2] -= nA[3 * i + 2]; }
    faceNormalInto(N, f, 1, null, 0);
  }
  var R = MORPH.R, lo = R.length ? R[0] : 0, hi = R.length ? R[R.length - 1] : -1;
  var span = hi - lo + 1, P = new Float32Array(9 * Math.max(span, 0)), Nn = new Float32Array(9 * Math.max(span, 0));
  // the corners of the faces from lo to hi: reached ones posed, the others as they are on the GPU (rest)
  for (var g = lo; g <= hi; g++) {
    var cg = [I[g], J[g], K[g]];
    for (var s2 = 0; s2 < 3; s2++) {
      var u2 = cg[s2], o = 9 * (g - lo) + 3 * s2, nx = N[3 * u2], ny = N[3 * u2 + 1], nz = N[3 * u2 + 2], l = Math.sqrt(nx * nx + ny * ny + nz * nz) || 1;
      P[o] = X[u2]; P[o + 1] = Y[u2]; P[o + 2] = Z[u2]; Nn[o] = nx / l; Nn[o + 1] = ny / l; Nn[o + 2] = nz / l;
    }
  }
  if (span > 0) {
    gl.bindBuffer(gl.ARRAY_BUFFER, m.bufP); gl.bufferSubData(gl.ARRAY_BUFFER, 36 * lo, P);
    gl.bindBuffer(gl.ARRAY_BUFFER, m.bufN); gl.bufferSubData(gl.ARRAY_BUFFER, 36 * lo, Nn);
  }
  gl.bindBuffer(gl.ARRAY_BUFFER, null);
  var on = {}; MORPH.names.forEach(function (k) { if (MORPH.T[k].w) on[k] = MORPH.T[k].w; });
  document.body.dataset.morphs = JSON.stringify(on);
  touched();
}
function setMorph(name, w) {  // weight of one target (0..1), the result re-posed
  if (!MORPH || !MORPH.T[name]) return false;
  MORPH.T[name].w = Math.max(0, Math.min(1, +w || 0));
  var r = document.querySelector('#morphs input[data-morph="' + name + '"]');
  if (r && +r.value !== MORPH.T[name].w) { r.value = String(MORPH.T[name].w); r.nextSibling.textContent = MORPH.T[name].w.toFixed(2); }
  poseMorphs(); return true;
}
function resetMorphs() {
  if (!MORPH) return;
  MORPH.names.forEach(function (k) { MORPH.T[k].w = 0; });
  document.querySelectorAll("#morphs input").forEach(function (r) { r.value = "0"; r.nextSibling.textContent = "0.00"; });
  poseMorphs();
}
setupMorphs();

// test and scripting hooks
window.faceliftViewer = {
  state: state, set: set, setCamera: setCamera, camera: function () { return cam; },
  frames: function () { return frames; },
  controlPoints: CP ? CP.names.slice() : [],
  screenOf: function (name) {  // CSS pixels in the canvas of a control point, and whether it faces the viewer
    var i = CP ? CP.names.indexOf(name) : -1; if (i < 0 || !lastMx) return null;
    var p = project(lastMx, CP.X[i]); return p ? { x: p[0], y: p[1], facing: facing(lastMx, i) } : null;
  },
  orbit: function (dAz, dEl) { cam.az += dAz; cam.el = Math.max(-1.5, Math.min(1.5, cam.el + dEl)); touched(); },
  pick: pickTriangle, renderer: RENDERER, software: SOFTWARE,
  textured: !!TEX, textureReady: function () { return texReady; },
  morphs: MORPH ? MORPH.names.slice() : [], setMorph: setMorph, resetMorphs: resetMorphs
};
$("status").style.display = "none";
setCamera("face");
sync();
requestAnimationFrame(function () { document.body.dataset.ready = "1"; });
})();

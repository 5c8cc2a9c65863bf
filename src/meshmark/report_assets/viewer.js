// meshmark evidence report: a small self-contained mesh viewer (no network, no library).
// WebGL with per-vertex colours and a headlight; a 2D-canvas painter's fallback where WebGL is
// unavailable. Drag to rotate, wheel (or pinch) to zoom, double-click to reset. The URL fragment
// "#yaw=30&pitch=10&zoom=1.2" sets the camera; "&only" shows the viewer alone, filling the window.
(function () {
  "use strict";
  const data = JSON.parse(document.getElementById("mesh-data").textContent);
  const canvas = document.getElementById("viewer");
  const status = document.getElementById("viewer-status");

  function decode(b64, Type) {
    const bin = atob(b64);
    const bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Type(bytes.buffer);
  }
  const pos = decode(data.positions, Float32Array);   // centred, scaled to the unit ball
  const tri = decode(data.faces, Uint32Array);
  const col = decode(data.colours, Uint8Array);
  const nV = pos.length / 3, nF = tri.length / 3;

  // Face-wise arrays (flat shading: a face's normal at its three corners).
  const P = new Float32Array(nF * 9), N = new Float32Array(nF * 9), C = new Uint8Array(nF * 9);
  for (let f = 0; f < nF; f++) {
    const a = tri[3 * f], b = tri[3 * f + 1], c = tri[3 * f + 2];
    const ux = pos[3 * b] - pos[3 * a], uy = pos[3 * b + 1] - pos[3 * a + 1], uz = pos[3 * b + 2] - pos[3 * a + 2];
    const vx = pos[3 * c] - pos[3 * a], vy = pos[3 * c + 1] - pos[3 * a + 1], vz = pos[3 * c + 2] - pos[3 * a + 2];
    let nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
    const l = Math.hypot(nx, ny, nz) || 1;
    nx /= l; ny /= l; nz /= l;
    [a, b, c].forEach((v, k) => {
      for (let d = 0; d < 3; d++) {
        P[9 * f + 3 * k + d] = pos[3 * v + d];
        C[9 * f + 3 * k + d] = col[3 * v + d];
      }
      N[9 * f + 3 * k] = nx; N[9 * f + 3 * k + 1] = ny; N[9 * f + 3 * k + 2] = nz;
    });
  }

  const cam = { yaw: 0, pitch: 0, zoom: 1 };
  const hash = new URLSearchParams(location.hash.slice(1));
  for (const k of ["yaw", "pitch", "zoom"]) if (hash.has(k)) cam[k] = parseFloat(hash.get(k)) || cam[k];
  if (hash.has("only")) document.body.classList.add("viewer-only");

  function rotation() {  // the same convention as meshmark.render.rotation: Rx(pitch) · Ry(yaw)
    const a = cam.yaw * Math.PI / 180, b = cam.pitch * Math.PI / 180;
    const ca = Math.cos(a), sa = Math.sin(a), cb = Math.cos(b), sb = Math.sin(b);
    return [ca, 0, sa, sb * sa, cb, -sb * ca, -cb * sa, sb, cb * ca];  // row-major 3×3
  }

  function fit() {
    const r = canvas.getBoundingClientRect(), dpr = window.devicePixelRatio || 1;
    canvas.width = Math.max(1, Math.round(r.width * dpr));
    canvas.height = Math.max(1, Math.round(r.height * dpr));
  }

  let draw;
  const gl = canvas.getContext("webgl", { preserveDrawingBuffer: true, antialias: true });
  if (gl) {
    const vs = `attribute vec3 p; attribute vec3 n; attribute vec3 c;
      uniform mat3 R; uniform vec2 s; varying vec3 vc; varying float vl;
      void main() { vec3 q = R * p; vec3 m = R * n;
        gl_Position = vec4(q.x * s.x, q.y * s.y, -q.z * 0.5, 1.0);
        vl = 0.25 + 0.75 * abs(m.z); vc = c; }`;
    const fs = `precision mediump float; varying vec3 vc; varying float vl;
      void main() { gl_FragColor = vec4(vc * vl, 1.0); }`;
    const prog = gl.createProgram();
    for (const [type, src] of [[gl.VERTEX_SHADER, vs], [gl.FRAGMENT_SHADER, fs]]) {
      const sh = gl.createShader(type);
      gl.shaderSource(sh, src); gl.compileShader(sh); gl.attachShader(prog, sh);
    }
    gl.linkProgram(prog); gl.useProgram(prog);
    function attribute(name, array, type, normalized) {
      const buf = gl.createBuffer();
      gl.bindBuffer(gl.ARRAY_BUFFER, buf); gl.bufferData(gl.ARRAY_BUFFER, array, gl.STATIC_DRAW);
      const loc = gl.getAttribLocation(prog, name);
      gl.enableVertexAttribArray(loc); gl.vertexAttribPointer(loc, 3, type, normalized, 0, 0);
    }
    attribute("p", P, gl.FLOAT, false);
    attribute("n", N, gl.FLOAT, false);
    attribute("c", C, gl.UNSIGNED_BYTE, true);
    const uR = gl.getUniformLocation(prog, "R"), uS = gl.getUniformLocation(prog, "s");
    gl.enable(gl.DEPTH_TEST);
    draw = function () {
      fit();
      gl.viewport(0, 0, canvas.width, canvas.height);
      gl.clearColor(1, 1, 1, 1); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      const R = rotation(), k = 0.95 * cam.zoom, asp = canvas.width / canvas.height;
      // uniformMatrix3fv takes columns: pass the transpose of the row-major R
      gl.uniformMatrix3fv(uR, false, [R[0], R[3], R[6], R[1], R[4], R[7], R[2], R[5], R[8]]);
      gl.uniform2f(uS, asp > 1 ? k / asp : k, asp > 1 ? k : k * asp);
      gl.drawArrays(gl.TRIANGLES, 0, nF * 3);
    };
    canvas.dataset.renderer = "webgl";
  } else {
    const ctx = canvas.getContext("2d");
    draw = function () {
      fit();
      const R = rotation(), w = canvas.width, h = canvas.height, k = 0.475 * cam.zoom * Math.min(w, h);
      const q = new Float32Array(nV * 3);
      for (let v = 0; v < nV; v++) for (let d = 0; d < 3; d++)
        q[3 * v + d] = R[3 * d] * pos[3 * v] + R[3 * d + 1] * pos[3 * v + 1] + R[3 * d + 2] * pos[3 * v + 2];
      const order = Array.from({ length: nF }, (_, f) => f);
      const depth = new Float32Array(nF);
      for (let f = 0; f < nF; f++) depth[f] = q[3 * tri[3 * f] + 2] + q[3 * tri[3 * f + 1] + 2] + q[3 * tri[3 * f + 2] + 2];
      order.sort((a, b) => depth[a] - depth[b]);   // far to near
      ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, w, h);
      for (const f of order) {
        const a = tri[3 * f], b = tri[3 * f + 1], c = tri[3 * f + 2];
        const nz = Math.abs(R[6] * N[9 * f] + R[7] * N[9 * f + 1] + R[8] * N[9 * f + 2]), l = 0.25 + 0.75 * nz;
        const rgb = [0, 1, 2].map((d) => Math.round(l * (col[3 * a + d] + col[3 * b + d] + col[3 * c + d]) / 3));
        ctx.fillStyle = ctx.strokeStyle = `rgb(${rgb})`;
        ctx.beginPath();
        ctx.moveTo(w / 2 + k * q[3 * a], h / 2 - k * q[3 * a + 1]);
        ctx.lineTo(w / 2 + k * q[3 * b], h / 2 - k * q[3 * b + 1]);
        ctx.lineTo(w / 2 + k * q[3 * c], h / 2 - k * q[3 * c + 1]);
        ctx.closePath(); ctx.fill(); ctx.stroke();
      }
    };
    canvas.dataset.renderer = "2d";
  }
  if (status) status.textContent = `${nV} vertices, ${nF} faces; ${canvas.dataset.renderer === "webgl" ? "WebGL" : "2D canvas"}. Drag to rotate, wheel to zoom, double-click to reset.`;

  let frame = 0;
  function redraw() { if (!frame) frame = requestAnimationFrame(() => { frame = 0; draw(); }); }
  let drag = null;
  canvas.addEventListener("pointerdown", (e) => { drag = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
  canvas.addEventListener("pointerup", () => { drag = null; });
  canvas.addEventListener("pointermove", (e) => {
    if (!drag) return;
    cam.yaw += 0.5 * (e.clientX - drag[0]);
    cam.pitch = Math.max(-89, Math.min(89, cam.pitch + 0.5 * (e.clientY - drag[1])));
    drag = [e.clientX, e.clientY]; redraw();
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault(); cam.zoom = Math.max(0.2, Math.min(20, cam.zoom * Math.exp(-0.001 * e.deltaY))); redraw();
  }, { passive: false });
  canvas.addEventListener("dblclick", () => { cam.yaw = 0; cam.pitch = 0; cam.zoom = 1; redraw(); });
  window.addEventListener("resize", redraw);
  draw();
  canvas.dataset.drawn = "1";
})();

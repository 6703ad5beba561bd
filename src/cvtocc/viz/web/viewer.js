// cvtocc viewer: ground truth and prediction of a scene's frames as instanced cubes (three.js, a classic
// script so that the folder opens from the file system). The data come from data.js (window.CVTOCC_DATA,
// written by `cvtocc view`): per frame the occupied voxels of each volume packed as little-endian uint32
// words, (linear index << 6) | (observed << 5) | class, linear index (i * Y + j) * Z + k over the [X, Y, Z] grid.
(function () {
  'use strict';
  const data = window.CVTOCC_DATA;
  if (!data || data.format !== 'cvtocc-viewer') {
    document.body.textContent = 'cvtocc viewer: data.js is missing or not a cvtocc-viewer file';
    return;
  }
  // Plain colours: a top face shows its class colour exactly, the sides a fixed fraction of it.
  THREE.ColorManagement.enabled = false;
  const FACE_SHADE = [0.8, 0.8, 0.65, 0.65, 1.0, 0.5];  // BoxGeometry's faces: +x, -x, +y, -y, +z, -z

  const params = new URLSearchParams(window.location.search);
  const grid = data.grid;
  const [X, Y, Z] = grid.dims;
  const size = grid.voxel_size;
  const lo = grid.range.slice(0, 3);

  function decode(b64) {
    if (!b64) return new Uint32Array(0);
    const bytes = Uint8Array.from(atob(b64), (c) => c.charCodeAt(0));
    const view = new DataView(bytes.buffer);
    const out = new Uint32Array(bytes.length / 4);
    for (let n = 0; n < out.length; ++n) out[n] = view.getUint32(4 * n, true);
    return out;
  }
  // Frames are decoded when first shown (a long scene's data.js holds many volumes).
  const frames = data.frames.map((f) => ({ meta: f, volumes: null }));
  function volumes(f) {
    if (!f.volumes) f.volumes = { gt: decode(f.meta.gt), pred: f.meta.pred ? decode(f.meta.pred) : null };
    return f.volumes;
  }
  const hasPred = data.frames.some((f) => f.pred !== null && f.pred !== undefined);
  const MODES = ['side', 'gt', 'pred'];

  // ---- state -------------------------------------------------------------------------------------------
  const state = {
    frame: Math.min(Math.max(parseInt(params.get('frame') || '0', 10) || 0, 0), frames.length - 1),
    mode: hasPred ? (MODES.includes(params.get('mode')) ? params.get('mode') : 'side') : 'gt',
    unobserved: params.get('unobserved') === '1',
    frusta: params.get('frusta') !== '0',
    hidden: new Set(),
  };

  // ---- three.js scene ----------------------------------------------------------------------------------
  const canvas = document.getElementById('canvas');
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: false, preserveDrawingBuffer: true });
  renderer.outputColorSpace = THREE.LinearSRGBColorSpace;
  renderer.setPixelRatio(1);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x1e2126);
  const camera = new THREE.PerspectiveCamera(50, 1, 0.5, 2000);
  camera.up.set(0, 0, 1);
  const views = { gt: new THREE.Group(), pred: new THREE.Group() };
  scene.add(views.gt, views.pred);
  const egoGroup = new THREE.Group();
  scene.add(egoGroup);

  const cube = new THREE.BoxGeometry(size[0] * 0.94, size[1] * 0.94, size[2] * 0.94);
  const shade = new Float32Array(cube.attributes.position.count * 3);
  for (let v = 0; v < cube.attributes.position.count; ++v) {
    const s = FACE_SHADE[Math.floor(v / 4)];
    shade.set([s, s, s], 3 * v);
  }
  cube.setAttribute('color', new THREE.BufferAttribute(shade, 3));
  const materials = data.classes.map((c) => new THREE.MeshBasicMaterial({ color: new THREE.Color(c.color), vertexColors: true }));

  function voxelCentre(linear, out) {
    const k = linear % Z, j = Math.floor(linear / Z) % Y, i = Math.floor(linear / (Y * Z));
    out.set(lo[0] + size[0] * (i + 0.5), lo[1] + size[1] * (j + 0.5), lo[2] + size[2] * (k + 0.5));
  }

  function clearGroup(g) {
    for (const m of [...g.children]) {
      g.remove(m);
      if (m.isInstancedMesh) m.dispose();
      else if (m.geometry && m.geometry !== cube) m.geometry.dispose();
      if (m.material && !materials.includes(m.material)) m.material.dispose();
    }
  }

  // One InstancedMesh per class and volume; the legend's toggles show and hide them.
  function buildVolume(group, words) {
    clearGroup(group);
    if (!words) return [];
    const perClass = data.classes.map(() => []);
    const counts = data.classes.map(() => 0);
    for (const w of words) {
      const cls = w & 31, observed = (w >> 5) & 1;
      counts[cls] += 1;
      if (observed || state.unobserved) perClass[cls].push(w >>> 6);
    }
    const m4 = new THREE.Matrix4(), p = new THREE.Vector3();
    perClass.forEach((list, cls) => {
      if (list.length === 0) return;
      const mesh = new THREE.InstancedMesh(cube, materials[cls], list.length);
      list.forEach((linear, n) => {
        voxelCentre(linear, p);
        mesh.setMatrixAt(n, m4.makeTranslation(p.x, p.y, p.z));
      });
      mesh.userData.cls = cls;
      mesh.visible = !state.hidden.has(cls);
      group.add(mesh);
    });
    return counts;
  }

  function buildEgo(meta) {
    clearGroup(egoGroup);
    if (!state.frusta) return;
    const e = data.ego;
    const body = new THREE.Mesh(new THREE.BoxGeometry(e.length, e.width, e.height),
                                new THREE.MeshBasicMaterial({ color: 0x8a8f99 }));
    body.position.set(e.centre[0], e.centre[1], e.centre[2]);
    egoGroup.add(body);
    const edges = new THREE.LineSegments(new THREE.EdgesGeometry(body.geometry), new THREE.LineBasicMaterial({ color: 0x2b2f36 }));
    edges.position.copy(body.position);
    egoGroup.add(edges);
    const pts = [];
    for (const f of meta.frusta) {
      const c = f.slice(0, 3);
      const corners = [f.slice(3, 6), f.slice(6, 9), f.slice(9, 12), f.slice(12, 15)];
      for (let n = 0; n < 4; ++n) {
        pts.push(...c, ...corners[n]);
        pts.push(...corners[n], ...corners[(n + 1) % 4]);
      }
    }
    const geo = new THREE.BufferGeometry();
    geo.setAttribute('position', new THREE.Float32BufferAttribute(pts, 3));
    egoGroup.add(new THREE.LineSegments(geo, new THREE.LineBasicMaterial({ color: 0xffe066 })));
  }

  // ---- camera control: orbit about a target, z up ------------------------------------------------------
  const orbit = { target: new THREE.Vector3(0, 0, 0), distance: 90, azimuth: Math.PI, elevation: 0.9 };
  function placeCamera() {
    const ce = Math.cos(orbit.elevation);
    camera.position.set(orbit.target.x + orbit.distance * ce * Math.cos(orbit.azimuth),
                        orbit.target.y + orbit.distance * ce * Math.sin(orbit.azimuth),
                        orbit.target.z + orbit.distance * Math.sin(orbit.elevation));
    camera.lookAt(orbit.target);
  }
  function topView() {
    const reach = Math.max(grid.range[3] - grid.range[0], grid.range[4] - grid.range[1]);
    const aspect = state.mode === 'side' ? 0.5 * canvasAspect() : canvasAspect();
    const fit = 0.5 * reach / Math.tan(THREE.MathUtils.degToRad(camera.fov / 2)) / Math.min(1, aspect);
    Object.assign(orbit, { distance: 1.05 * fit + grid.range[5], azimuth: Math.PI, elevation: Math.PI / 2 - 1e-4 });
    orbit.target.set(0.5 * (grid.range[0] + grid.range[3]), 0.5 * (grid.range[1] + grid.range[4]), 0);
  }
  function chaseView() {
    Object.assign(orbit, { distance: 45, azimuth: Math.PI, elevation: 0.55 });
    orbit.target.set(12, 0, 0);
  }
  let drag = null;
  canvas.addEventListener('contextmenu', (e) => e.preventDefault());
  canvas.addEventListener('pointerdown', (e) => {
    drag = { x: e.clientX, y: e.clientY, pan: e.button === 2 || e.shiftKey };
    canvas.setPointerCapture(e.pointerId);
  });
  canvas.addEventListener('pointerup', () => { drag = null; });
  canvas.addEventListener('pointermove', (e) => {
    if (!drag) return;
    const dx = e.clientX - drag.x, dy = e.clientY - drag.y;
    drag.x = e.clientX;
    drag.y = e.clientY;
    if (drag.pan) {
      const s = orbit.distance / 600;
      const fwd = new THREE.Vector3(-Math.cos(orbit.azimuth), -Math.sin(orbit.azimuth), 0);
      const left = new THREE.Vector3(-fwd.y, fwd.x, 0);
      orbit.target.addScaledVector(left, dx * s).addScaledVector(fwd, dy * s);
    } else {
      orbit.azimuth -= dx * 0.006;
      orbit.elevation = Math.min(Math.PI / 2 - 1e-4, Math.max(0.02, orbit.elevation + dy * 0.006));
    }
    requestRender();
  });
  canvas.addEventListener('wheel', (e) => {
    e.preventDefault();
    orbit.distance = Math.min(600, Math.max(3, orbit.distance * Math.exp(e.deltaY * 0.001)));
    requestRender();
  }, { passive: false });

  // ---- drawing -----------------------------------------------------------------------------------------
  function canvasAspect() {
    return Math.max(1, canvas.clientWidth) / Math.max(1, canvas.clientHeight);
  }
  let renders = 0;
  function render() {
    const w = canvas.clientWidth, h = canvas.clientHeight;
    if (canvas.width !== w || canvas.height !== h) renderer.setSize(w, h, false);
    placeCamera();
    renderer.setScissorTest(true);
    const panes = state.mode === 'side' ? [['gt', 0, w / 2], ['pred', w / 2, w - w / 2]] : [[state.mode, 0, w]];
    for (const [which, x, width] of panes) {
      views.gt.visible = which === 'gt';
      views.pred.visible = which === 'pred';
      camera.aspect = width / h;
      camera.updateProjectionMatrix();
      renderer.setViewport(x, 0, width, h);
      renderer.setScissor(x, 0, width, h);
      renderer.render(scene, camera);
    }
    renderer.setScissorTest(false);
    renders += 1;
    document.body.dataset.renders = String(renders);
  }
  let pending = false;
  function requestRender() {
    if (pending) return;
    pending = true;
    requestAnimationFrame(() => { pending = false; render(); });
  }
  window.addEventListener('resize', requestRender);

  // ---- controls ----------------------------------------------------------------------------------------
  const legend = document.getElementById('legend');
  const countCells = {};
  data.classes.forEach((c, cls) => {
    if (!c.present || cls === data.free_label) return;  // classes of no frame shown
    const label = document.createElement('label');
    const box = document.createElement('input');
    box.type = 'checkbox';
    box.checked = true;
    box.id = 'class-' + cls;
    box.dataset.class = c.name;
    box.addEventListener('change', () => {
      if (box.checked) state.hidden.delete(cls); else state.hidden.add(cls);
      for (const g of [views.gt, views.pred]) for (const m of g.children) if (m.userData.cls === cls) m.visible = box.checked;
      requestRender();
    });
    const swatch = document.createElement('span');
    swatch.className = 'swatch';
    swatch.style.background = c.color;
    const name = document.createElement('span');
    name.textContent = c.name;
    const count = document.createElement('span');
    count.className = 'count';
    countCells[cls] = count;
    label.append(box, swatch, name, count);
    legend.append(label);
  });

  const slider = document.getElementById('frame');
  slider.max = String(frames.length - 1);
  slider.value = String(state.frame);
  slider.addEventListener('input', () => { state.frame = parseInt(slider.value, 10); showFrame(); });
  const modeSelect = document.getElementById('mode');
  modeSelect.value = state.mode;
  if (!hasPred) for (const o of modeSelect.options) o.disabled = o.value !== 'gt';
  modeSelect.addEventListener('change', () => { state.mode = modeSelect.value; captions(); requestRender(); });
  const unobserved = document.getElementById('unobserved');
  unobserved.checked = state.unobserved;
  unobserved.addEventListener('change', () => { state.unobserved = unobserved.checked; showFrame(); });
  const frusta = document.getElementById('frusta');
  frusta.checked = state.frusta;
  frusta.addEventListener('change', () => { state.frusta = frusta.checked; showFrame(); });
  document.getElementById('view-top').addEventListener('click', () => { topView(); requestRender(); });
  document.getElementById('view-chase').addEventListener('click', () => { chaseView(); requestRender(); });
  document.getElementById('source').textContent =
      `${data.dataset} · scene ${data.scene}` + (data.method ? ` · ${data.method}` : '');

  function captions() {
    const left = document.getElementById('caption-left'), right = document.getElementById('caption-right');
    left.textContent = state.mode === 'pred' ? 'prediction' : 'ground truth';
    right.textContent = state.mode === 'side' ? 'prediction' : '';
  }

  function showFrame() {
    const f = frames[state.frame];
    const v = volumes(f);
    document.getElementById('frame-label').textContent = `${state.frame + 1} / ${frames.length} (frame ${f.meta.index})`;
    const gtCounts = buildVolume(views.gt, v.gt);
    const predCounts = buildVolume(views.pred, v.pred);
    for (const [cls, cell] of Object.entries(countCells)) {
      cell.textContent = `${gtCounts[cls] || 0}` + (v.pred ? ` / ${predCounts[cls] || 0}` : '');
    }
    buildEgo(f.meta);
    const strip = document.getElementById('images');
    strip.replaceChildren();
    for (const im of f.meta.images) {
      const fig = document.createElement('figure');
      const img = document.createElement('img');
      img.src = im.file;
      img.alt = im.camera;
      const cap = document.createElement('figcaption');
      cap.textContent = im.camera;
      fig.append(img, cap);
      strip.append(fig);
    }
    render();
  }

  if (params.get('view') === 'top') topView(); else chaseView();
  captions();
  showFrame();
  window.cvtoccViewer = { frames: frames.length, setFrame(i) { slider.value = String(i); state.frame = i; showFrame(); }, render };
  document.body.dataset.ready = '1';
})();

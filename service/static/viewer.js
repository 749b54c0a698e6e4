// The cadloc viewer: one module, no framework. It reads the same documents a cell controller reads
// (the Assembly, its correction history, the Correction, PartFeatures, experiment jobs) and draws the
// glTF scenes the service builds (/v1/.../scene.glb). The API key, when the service asks for one, is
// kept in sessionStorage and sent as an Authorization header, never in a URL.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';

const KEY = 'cadloc.apiKey';
const BACKGROUND = 0xeef1f5;
const HIGHLIGHT = new THREE.Color(0xb07800);
const $ = (sel) => document.querySelector(sel);
const params = new URLSearchParams(location.search);

// ---------------------------------------------------------------- talking to the service
class ApiError extends Error {
  constructor(status, detail) { super(detail); this.status = status; }
}

let keyPrompt = null;
function askKey(why) {
  if (!keyPrompt) {
    keyPrompt = new Promise((resolve) => {
      const form = $('#key-form');
      form.hidden = false;
      setState('key', why);
      $('#key').focus();
      form.addEventListener('submit', (ev) => {
        ev.preventDefault();
        sessionStorage.setItem(KEY, $('#key').value.trim());
        $('#key').value = '';
        form.hidden = true;
        keyPrompt = null;
        setState('loading', 'Loading…');
        resolve();
      }, { once: true });
    });
  }
  return keyPrompt;
}

async function api(path, as = 'json', tries = 3) {
  const headers = { Accept: as === 'json' ? 'application/json' : '*/*' };
  const key = sessionStorage.getItem(KEY);
  if (key) headers.Authorization = `Bearer ${key}`;
  const r = await fetch(path, { headers, credentials: 'omit' });
  if ((r.status === 401 || r.status === 403) && tries > 0) {
    const detail = (await r.json().catch(() => ({}))).detail || 'An API key is required.';
    if (r.status === 403 && key) throw new ApiError(r.status, detail);
    await askKey(detail);
    return api(path, as, tries - 1);
  }
  if (!r.ok) {
    const detail = (await r.json().catch(() => ({}))).detail || `${r.status} ${r.statusText}`;
    throw new ApiError(r.status, detail);
  }
  if (as === 'json') return r.json();
  if (as === 'blob') return r.blob();
  return r.arrayBuffer();
}

const enc = encodeURIComponent;

function setState(state, message) {
  document.body.dataset.state = state;
  $('#message').textContent = message || '';
}

// ---------------------------------------------------------------- the 3-D view
const canvas = $('#canvas');
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
renderer.setClearColor(BACKGROUND);
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(35, 1, 0.001, 100);
scene.add(new THREE.HemisphereLight(0xffffff, 0x9aa3ad, 2.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(0.4, 1, 0.6);
camera.add(sun);
scene.add(camera);
const controls = new OrbitControls(camera, canvas);
controls.addEventListener('change', render);

let frames = 0;
function render() {
  renderer.render(scene, camera);
  frames += 1;
  canvas.dataset.frames = String(frames);
}

function resize() {
  const w = canvas.clientWidth, h = canvas.clientHeight;
  if (!w || !h) return;
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  render();
}
new ResizeObserver(resize).observe(canvas);

const view = {
  root: null,            // the loaded glTF scene
  nodes: new Map(),      // original glTF node name -> Object3D
  instances: new Set(),  // instance (or part) names
  selected: null,
  highlighted: new Set(),
  saved: new Map(),      // line -> its own material, while highlighted
};

function fit(object) {
  // frame the parts where they were placed (not their ghosts, which may lie far off)
  const box = new THREE.Box3();
  for (const name of view.instances) {
    const o = view.nodes.get(name);
    if (o) box.union(new THREE.Box3().setFromObject(o));
  }
  if (box.isEmpty()) box.setFromObject(object);
  if (box.isEmpty()) return;
  const sphere = box.getBoundingSphere(new THREE.Sphere());
  const r = Math.max(sphere.radius, 1e-3);
  const d = r / Math.sin(THREE.MathUtils.degToRad(camera.fov / 2)) * 1.1;
  // from the front right, above: world (1, -1.3, 0.9) in the glTF's Y-up frame is (1, 0.9, 1.3)
  const dir = new THREE.Vector3(1, 0.9, 1.3).normalize();
  camera.position.copy(sphere.center).addScaledVector(dir, d);
  camera.near = d / 100; camera.far = d * 10;
  camera.updateProjectionMatrix();
  controls.target.copy(sphere.center);
  controls.update();
}

async function loadScene(url) {
  const buf = await api(url, 'binary');
  const gltf = await new GLTFLoader().parseAsync(buf, '');
  if (view.root) scene.remove(view.root);
  view.root = gltf.scene;
  view.nodes.clear();
  view.root.traverse((o) => {
    if (o.userData.name) view.nodes.set(o.userData.name, o);
    if (o.material) o.material = o.material.clone();  // highlighting one must not light its twins
  });
  scene.add(view.root);
  scene.updateMatrixWorld(true);
  fit(view.root);
}

const suffix = (name, s) => name.endsWith(s);

function applyVisibility() {
  if (!view.root) return;
  const ghosts = $('#toggle-ghosts').checked;
  const feats = $('#toggle-features').checked;
  const alts = $('#toggle-alternatives').checked;
  for (const [name, o] of view.nodes) {
    if (suffix(name, '/observed')) o.visible = ghosts;
    else if (suffix(name, '/alternative')) o.visible = alts;
    else if (suffix(name, '/features')) {
      o.visible = true;
      for (const child of o.children) {
        child.visible = feats || view.highlighted.has(child.userData.name);
      }
    }
  }
  render();
}

function setHighlight(names) {
  for (const [line, mat] of view.saved) line.material = mat;
  view.saved.clear();
  view.highlighted = new Set(names);
  for (const [name, o] of view.nodes) {
    const on = view.highlighted.has(name) || name === view.selected;
    o.traverse((m) => {
      if (m !== o && m.userData.name) return;  // named children are handled by their own entry
      if (m.isMesh && m.material.emissive) m.material.emissive.copy(on ? HIGHLIGHT : new THREE.Color(0));
      if (on && (m.isLine || m.isLineSegments)) {
        view.saved.set(m, m.material);
        m.material = new THREE.LineBasicMaterial({ color: 0xffb000 });
      }
    });
  }
  applyVisibility();
}

function instanceOf(object) {
  for (let o = object; o; o = o.parent) {
    const name = o.userData.name;
    if (!name) continue;
    if (view.instances.has(name)) return name;
    for (const s of ['/observed', '/alternative', '/spin']) {
      if (suffix(name, s) && view.instances.has(name.slice(0, -s.length))) return name.slice(0, -s.length);
    }
  }
  return null;
}

function shown(o) {
  for (; o; o = o.parent) if (!o.visible) return false;
  return true;
}

const raycaster = new THREE.Raycaster();
let down = null;
canvas.addEventListener('pointerdown', (ev) => { down = [ev.clientX, ev.clientY]; });
canvas.addEventListener('pointerup', (ev) => {
  if (!down || Math.hypot(ev.clientX - down[0], ev.clientY - down[1]) > 4 || !view.root) return;
  const rect = canvas.getBoundingClientRect();
  const ndc = new THREE.Vector2(((ev.clientX - rect.left) / rect.width) * 2 - 1,
    -((ev.clientY - rect.top) / rect.height) * 2 + 1);
  raycaster.setFromCamera(ndc, camera);
  const hit = raycaster.intersectObject(view.root, true).find((h) => h.object.isMesh && shown(h.object));
  const name = hit ? instanceOf(hit.object) : null;
  if (name) onPick(name);
});

let onPick = () => {};

// Where an instance is drawn on the screen (CSS pixels): for people scripting the page and for tests.
function screenPoint(name) {
  const o = view.nodes.get(name);
  if (!o) return null;
  const box = new THREE.Box3().setFromObject(o, true);
  const p = box.getCenter(new THREE.Vector3()).project(camera);
  const rect = canvas.getBoundingClientRect();
  return { x: rect.left + (p.x + 1) / 2 * rect.width, y: rect.top + (1 - p.y) / 2 * rect.height };
}
window.cadlocViewer = { screenPoint, select: (name) => onPick(name) };

// ---------------------------------------------------------------- tables and panels
function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === 'dataset') Object.assign(e.dataset, v);
    else if (k === 'class') e.className = v;
    else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c instanceof Node ? c : document.createTextNode(c ?? ''));
  return e;
}

const mm = (m) => (m == null ? '–' : (m * 1e3).toFixed(2));
const deg = (r) => (r == null ? '–' : THREE.MathUtils.radToDeg(r).toFixed(2));
const conf = (c) => (c == null ? '–' : Number(c).toFixed(3));

function residualText(res) {
  return res ? `${mm(res.position)} mm, ${deg(res.angle)}°` : '–';
}

function field(dl, label, value, name) {
  const dd = el('dd', name ? { 'data-field': name } : {}, value);
  dl.append(el('dt', {}, label), dd);
}

// ---------------------------------------------------------------- an assembly's correction
async function showAssembly(assemblyId, correctionId) {
  const asm = await api(`/v1/assemblies/${enc(assemblyId)}`);
  $('#title').textContent = `assembly ${asm.name || ''} · ${assemblyId}`;
  const hist = await api(`/v1/assemblies/${enc(assemblyId)}/corrections?limit=100`);
  const items = hist.corrections || hist.items || [];
  const picker = $('#history');
  picker.replaceChildren(...items.map((it) => el('option', { value: String(it.id) },
    `#${String(it.id).slice(0, 8)} · ${it.created ? new Date(it.created).toLocaleString() : ''}`)));
  $('#history-section').hidden = items.length === 0;
  if (!items.length) {
    setState('ready', 'This assembly has no correction yet: POST observed poses to /v1/assemblies/{id}/corrections.');
    return;
  }
  let item = correctionId ? items.find((it) => String(it.id) === String(correctionId)) : items[0];
  if (!item) item = await api(`/v1/assemblies/${enc(assemblyId)}/corrections/${enc(correctionId)}`);
  picker.value = String(item.id);
  picker.onchange = () => {
    const next = new URLSearchParams({ assembly: assemblyId, correction: picker.value });
    history.replaceState(null, '', `/viewer?${next}`);
    run(() => showAssembly(assemblyId, picker.value));
  };
  const parts = item.result.parts;
  view.instances = new Set(Object.keys(parts));
  await loadScene(`/v1/assemblies/${enc(assemblyId)}/corrections/${enc(item.id)}/scene.glb`);
  const tbody = $('#parts tbody');
  tbody.replaceChildren(...Object.entries(parts).map(([name, p]) => {
    const tr = el('tr', { dataset: { instance: name, status: p.status } },
      el('td', {}, name),
      el('td', {}, el('span', { class: 'badge' }, p.status.replace('_', ' '))),
      el('td', { class: 'num', 'data-field': 'confidence' }, conf(p.confidence)),
      el('td', { class: 'num', 'data-field': 'residual' }, residualText(p.residual)),
      el('td', { 'data-field': 'reason' }, p.reason || (p.free && p.free.length ? `free: ${p.free.join(', ')}` : '')));
    tr.addEventListener('click', () => onPick(name));
    return tr;
  }));
  onPick = (name) => selectInstance(name, parts, asm);
  $('#parts-section').hidden = false;
  $('#toggles').hidden = false;
  $('#legend').hidden = false;
  $('#toggle-features').checked = false;
  $('#details').hidden = true;
  view.selected = null;
  setHighlight([]);
  const counts = {};
  for (const p of Object.values(parts)) counts[p.status] = (counts[p.status] || 0) + 1;
  setState('ready', Object.entries(counts).map(([s, n]) => `${n} ${s.replace('_', ' ')}`).join(' · '));
}

function selectInstance(name, parts, asm) {
  const p = parts[name];
  if (!p) return;
  view.selected = name;
  for (const tr of document.querySelectorAll('#parts tbody tr')) {
    tr.classList.toggle('selected', tr.dataset.instance === name);
  }
  const details = $('#details');
  details.hidden = false;
  details.dataset.instance = name;
  details.dataset.status = p.status;
  $('#details-title').textContent = name;
  const dl = $('#details-fields');
  dl.replaceChildren();
  field(dl, 'part', asm.parts[name] || '');
  field(dl, 'status', p.status, 'status');
  field(dl, 'confidence', conf(p.confidence), 'confidence');
  field(dl, 'residual', residualText(p.residual), 'residual');
  field(dl, 'free', (p.free || []).join(', ') || 'none', 'free');
  if (p.reason) field(dl, 'reason', p.reason, 'reason');
  if (p.alternative) {
    const a = p.alternative;
    const prob = a.probability == null ? '' : `p = ${conf(a.probability)}, `;
    field(dl, 'alternative', `${prob}${(a.constraints || []).length} mates`, 'alternative');
  }
  const mates = p.constraints || [];
  $('#constraints tbody').replaceChildren(...(mates.length ? mates.map((c) => el('tr', {},
    el('td', {}, c.kind), el('td', {}, c.feature), el('td', {}, c.target_instance), el('td', {}, c.target_feature)))
    : [el('tr', {}, el('td', { colspan: '4' }, name === asm.base ? 'the base: held as given' : 'no mate'))]));
  const names = mates.flatMap((c) => [`${name}/${c.feature}`, `${c.target_instance}/${c.target_feature}`]);
  setHighlight(names);
}

// ---------------------------------------------------------------- a part and its features
function featureRows(f) {
  const rows = [];
  const resting = new Set(f.resting_planes || []);
  for (const p of f.planes || []) {
    rows.push([p.id, resting.has(p.id) ? 'plane (resting)' : 'plane',
      `area ${(p.area * 1e6).toFixed(1)} mm²`, `normal [${p.normal.map((v) => v.toFixed(3)).join(', ')}]`]);
  }
  for (const h of f.holes || []) {
    rows.push([h.id, 'hole', `r ${mm(h.radius)}, depth ${mm(h.depth)}`, h.through ? 'through' : 'blind']);
  }
  for (const h of f.polygonal_holes || []) {
    rows.push([h.id, `${h.sides}-sided hole`, `${mm(h.width)} × ${mm(h.height)}, depth ${mm(h.depth)}`,
      h.through ? 'through' : 'blind']);
  }
  for (const p of f.pegs || []) {
    const size = p.shape === 'round' ? `r ${mm(p.radius)}` : `${mm(p.width)} × ${mm(p.height)}`;
    rows.push([p.id, `${p.shape} peg`, `${size}, length ${mm(p.length)}`, '']);
  }
  for (const a of f.axes || []) {
    rows.push([a.id, `${a.kind} axis`, '', (a.features || []).join(', ')]);
  }
  return rows;
}

async function showPart(partId) {
  const part = await api(`/v1/parts/${enc(partId)}`);
  const f = part.features;
  $('#title').textContent = `part ${f.name} · ${partId}`;
  view.instances = new Set([f.name]);
  await loadScene(`/v1/parts/${enc(partId)}/scene.glb`);
  $('#features tbody').replaceChildren(...featureRows(f).map(([id, kind, size, notes]) => {
    const tr = el('tr', { dataset: { feature: id } }, el('td', {}, id), el('td', {}, kind),
      el('td', { class: 'num' }, size), el('td', {}, notes));
    tr.addEventListener('click', () => {
      for (const r of document.querySelectorAll('#features tbody tr')) r.classList.toggle('selected', r === tr);
      setHighlight([`${f.name}/${id}`]);
    });
    return tr;
  }));
  onPick = () => {};
  $('#features-section').hidden = false;
  const toggles = $('#toggles');
  toggles.hidden = false;
  $('#toggle-ghosts').parentElement.hidden = true;
  $('#toggle-alternatives').parentElement.hidden = true;
  $('#toggle-features').checked = true;
  setHighlight([]);
  setState('ready', `${featureRows(f).length} features · ${(f.resting_planes || []).length} resting planes`);
}

// ---------------------------------------------------------------- experiments run through the service
async function showExperiments() {
  let list;
  try {
    list = await api('/v1/experiments?limit=5');
  } catch (e) {
    return;  // a service without experiments, or a key that may not read them
  }
  const box = $('#experiment-list');
  box.replaceChildren();
  for (const job of list.items || []) {
    const r = job.request;
    const rate = job.result ? ` · ${(job.result.overall.correct_rate * 100).toFixed(1)} % right` : '';
    const div = el('div', { dataset: { experiment: job.id, status: job.status } },
      el('p', {}, `${r.experiment} · ${r.runs} runs · ${r.method} · ${r.noise} noise · ${job.status}${rate}`));
    const figs = el('div', { class: 'figures' });
    for (const fig of job.figures || []) {
      const blob = await api(fig.href, 'blob');
      const url = URL.createObjectURL(blob);
      figs.append(el('a', { href: url, target: '_blank', 'data-figure': fig.instance, title: fig.instance },
        el('img', { src: url, alt: `${fig.instance}: errors before and after correction` })));
    }
    div.append(figs);
    box.append(div);
  }
  $('#experiments').hidden = !(list.items || []).length;
}

// ---------------------------------------------------------------- the landing form
async function showLanding() {
  const form = $('#open-form');
  form.hidden = false;
  form.addEventListener('submit', (ev) => {
    ev.preventDefault();
    const a = $('#open-assembly').value.trim(), p = $('#open-part').value.trim();
    if (a) location.search = `?assembly=${enc(a)}`;
    else if (p) location.search = `?part=${enc(p)}`;
  });
  try {
    const list = await api('/v1/assemblies?limit=20');
    for (const a of list.items || []) {
      const link = el('a', { href: `/viewer?assembly=${enc(a.id)}` }, a.name || a.id);
      $('#assembly-list').append(el('li', {}, link));
    }
  } catch (e) {
    // a service without an assembly list: the id is typed in
  }
  setState('ready', 'Open an assembly or a part.');
}

for (const id of ['#toggle-ghosts', '#toggle-features', '#toggle-alternatives']) {
  $(id).addEventListener('change', applyVisibility);
}

async function run(task) {
  setState('loading', 'Loading…');
  try {
    await task();
  } catch (e) {
    console.error(e);
    setState('error', e.message || String(e));
  }
}

run(async () => {
  if (params.get('assembly')) await showAssembly(params.get('assembly'), params.get('correction'));
  else if (params.get('part')) await showPart(params.get('part'));
  else await showLanding();
  await showExperiments();
});

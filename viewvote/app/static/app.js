// viewvote's page: set up a run, follow its jobs, and read the results. Everything it shows comes
// from the JSON API; the only arithmetic done here is counting scores against the threshold
// the slider sets (TP/FN/TN/FP and the rates), so that moving it is instant. The scene mode labels
// a scene (a job like the others) and shows its objects in a three.js view, coloured by label.
import { SceneViewer, Viewer, fetchPoints } from './viewer.js';
import { ThresholdChart } from './charts.js';

const $ = (id) => document.getElementById(id);
const BLUE = [0.2, 0.4, 0.8], ORANGE = [0.88, 0.48, 0.12], GREEN = [0.12, 0.6, 0.32], RED = [0.8, 0.16, 0.1];

const state = {
  config: null,
  models: [],
  networks: [],
  labels: new Map(),      // network -> labels
  negativeSets: [],
  model: null,
  previewIndices: new Set(),
  cameras: [],
  jobs: new Map(),        // id -> snapshot
  ownJobs: new Set(),
  streams: new Map(),
  result: null,
  block: null,
  threshold: null,
  charts: [],
  sphereViewer: null,
  sphereModelId: null,
  autoTarget: null,       // the target the page filled in from a sample (replaced when the model changes)
  scenes: [],
  sceneJob: null,         // the id of the scene job this page started last
  sceneResult: null,
  sceneJobId: null,       // the job whose scene result is shown
  sceneViewer: null,
};

// -- small helpers ----------------------------------------------------------------------------------

/** Build an element; children are nodes or strings (always text, never HTML). */
function h(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === 'class') node.className = v;
    else if (k === 'text') node.textContent = v;
    else if (k.startsWith('on')) node.addEventListener(k.slice(2), v);
    else if (v === true) node.setAttribute(k, '');
    else node.setAttribute(k, String(v));
  }
  for (const c of children.flat()) if (c !== null && c !== undefined) node.append(c);
  return node;
}

const pct = (x, d = 1) => (x === null || x === undefined ? '–' : `${(100 * x).toFixed(d)} %`);
const pctValue = (x, d = 1) => (x === null || x === undefined ? '–' : `${Number(x).toFixed(d)} %`);
const num = (x, d = 3) => (x === null || x === undefined ? '–' : Number(x).toPrecision(d));
const deg = (x) => `${Math.round(x * 10) / 10}°`;

function debounce(fn, ms) {
  let timer = null;
  return (...args) => { clearTimeout(timer); timer = setTimeout(() => fn(...args), ms); };
}

class ApiError extends Error {
  constructor(message, status) { super(message); this.status = status; }
}

/** Call the JSON API; errors become ApiError with the server's message. */
async function api(path, { method = 'GET', json, body, headers = {} } = {}) {
  const options = { method, headers: { Accept: 'application/json', ...headers } };
  if (json !== undefined) {
    options.body = JSON.stringify(json);
    options.headers['Content-Type'] = 'application/json';
  } else if (body !== undefined) {
    options.body = body;
    options.headers['Content-Type'] = 'application/octet-stream';
  }
  let response;
  try {
    response = await fetch(path, options);
  } catch (error) {
    throw new ApiError(`the viewvote server does not answer (${error.message}); is it still running?`, 0);
  }
  const text = await response.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch { data = null; }
  if (!response.ok) throw new ApiError(data?.error || `${response.status} ${response.statusText}`, response.status);
  return data;
}

function alertBox(message, kind = 'error') {
  const box = h('div', { class: `alert ${kind === 'info' ? 'info' : ''}` },
    h('span', { text: message }),
    h('button', { type: 'button', class: 'small ghost', 'aria-label': 'Dismiss message', onclick: () => box.remove(), text: 'Dismiss' }));
  $('alerts').append(box);
  if (kind === 'info') setTimeout(() => box.remove(), 6000);
}

function setStatus(id, text, kind = '') {
  const node = $(id);
  node.textContent = text;
  node.className = node.className.replace(/\b(error|ok)\b/g, '').trim() + (kind ? ` ${kind}` : '');
}

function viridis(t) {
  const stops = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  const x = Math.min(1, Math.max(0, Number.isFinite(t) ? t : 0)) * (stops.length - 1);
  const i = Math.min(stops.length - 2, Math.floor(x)), f = x - i;
  return stops[i].map((c, k) => (c + f * (stops[i + 1][k] - c)) / 255);
}

// -- models -----------------------------------------------------------------------------------------

async function loadModels(selectId) {
  const { models } = await api('/api/models');
  state.models = models;
  const select = $('model-select');
  const groups = [['sample', 'Bundled samples'], ['upload', 'Your uploads']];
  select.replaceChildren(...groups.map(([kind, label]) => {
    const items = models.filter((m) => m.kind === kind);
    return items.length ? h('optgroup', { label }, items.map((m) => h('option', { value: m.id, text: m.name }))) : null;
  }).filter(Boolean));
  const keep = selectId || state.model?.id || models[0]?.id;
  if (keep) select.value = keep;
  renderNegativeModels();
}

function describeModel(m) {
  const i = m.info || {};
  const parts = [];
  if (i.n_faces) parts.push(`${i.n_faces.toLocaleString()} faces`);
  if (i.n_points) parts.push(`${i.n_points.toLocaleString()} points`);
  if (i.n_parts > 1) parts.push(`${i.n_parts} parts`);
  if (i.textured) parts.push('textured');
  if (m.files?.length) parts.push(m.files.join(', '));
  if (m.credit) parts.push(m.credit);
  let text = parts.join(' · ');
  if (i.missing_textures?.length) text += ` — missing textures: ${i.missing_textures.join(', ')}`;
  return text || (m.kind === 'sample' ? 'Bundled sample' : 'Uploaded model');
}

async function selectModel(id) {
  const model = state.models.find((m) => m.id === id);
  if (!model) return;
  const changed = state.model?.id !== id;
  state.model = model;
  $('model-info').textContent = describeModel(model);
  if (changed) {
    $('up-select').value = model.up;
    const current = $('target').value.trim();
    if (!current || current === state.autoTarget) {  // replace only what the page itself filled in
      $('target').value = model.suggested_target || '';
      state.autoTarget = model.suggested_target || null;
      checkTarget();
    }
  }
  renderNegativeModels();
  await showModel();
  schedulePreview();
}

let modelSeq = 0;

async function showModel() {
  if (!state.model) return;
  const up = $('up-select').value;
  const seq = ++modelSeq;  // a slower, older load must not replace a newer model
  try {
    await viewer.setModel(`/api/models/${encodeURIComponent(state.model.id)}/preview.glb?up=${encodeURIComponent(up)}`,
      () => seq === modelSeq);
  } catch (error) {
    alertBox(`The 3D preview of ${state.model.name} could not be shown: ${error.message}`);
  }
}

async function uploadModel(file) {
  if (!file) return;
  const mb = (file.size / 1048576).toFixed(1);
  const limit = state.config?.limits?.max_upload_bytes;
  if (limit && file.size > limit) {
    setStatus('upload-status', `${file.name} is ${mb} MB; the limit is ${(limit / 1048576).toFixed(0)} MB.`, 'error');
    return;
  }
  setStatus('upload-status', `Uploading and checking ${file.name} (${mb} MB)…`);
  try {
    const entry = await api(`/api/models?name=${encodeURIComponent(file.name)}`, { method: 'POST', body: file });
    await loadModels(entry.id);
    const shown = selectModel(entry.id);  // the model is chosen at once; its 3D preview follows
    setStatus('upload-status', `Uploaded ${entry.name}: ${describeModel(entry)}`, 'ok');
    await shown;
  } catch (error) {
    setStatus('upload-status', `Upload refused: ${error.message}`, 'error');
  } finally {
    $('model-file').value = '';
  }
}

// -- view sphere and preview -----------------------------------------------------------------------

function numberField(id, { optional = false } = {}) {
  const input = $(id);
  const raw = input.value.trim();
  if (optional && raw === '') { input.removeAttribute('aria-invalid'); return null; }
  const value = Number(raw);
  const bad = raw === '' || !Number.isFinite(value) || (input.min !== '' && value < Number(input.min)) || (input.max !== '' && value > Number(input.max));
  input.setAttribute('aria-invalid', bad ? 'true' : 'false');
  if (bad) throw new ApiError(`${input.labels?.[0]?.textContent || id}: enter a number from ${input.min} to ${input.max}`, 0);
  return value;
}

function viewParams() {
  const layout = $('layout').value;
  const params = { layout, max_polar: numberField('max-polar') };
  if (layout === 'grid') {
    params.azimuth_step = numberField('azimuth-step');
    params.polar_step = numberField('polar-step');
  } else {
    params.n_views = Math.round(numberField('n-views'));
  }
  return params;
}

function renderParams() {
  const size = numberField('image-size', { optional: true });
  return { size: size === null ? null : Math.round(size), projection: $('projection').value, light: $('light').value, crop: $('crop').checked };
}

function cameraColor(i) {
  return state.previewIndices.has(i) ? ORANGE : BLUE;
}

const updateCameras = debounce(async () => {
  let views;
  try { views = viewParams(); } catch (error) { setStatus('views-count', error.message, 'error'); return; }
  try {
    const data = await api('/api/views', { method: 'POST', json: { views } });
    state.cameras = data.cameras.map((c) => c.slice(0, 3));
    const s = data.sphere;
    const rings = views.layout === 'grid' ? ` (${Math.round(data.n_views / Math.max(1, new Set(data.cameras.map((c) => c[4])).size))} azimuths × ${new Set(data.cameras.map((c) => c[4])).size} polar rings, up to ${deg(s.max_polar)})` : '';
    setStatus('views-count', `${data.n_views} views${rings}`, 'ok');
    viewer.setCameras(state.cameras, cameraColor, state.previewIndices);
    viewer.showCameras($('show-cameras').checked);
    updateRunSummary(data.n_views);
  } catch (error) {
    setStatus('views-count', error.message, 'error');
  }
}, 150);

let previewSeq = 0;
const schedulePreview = debounce(() => renderPreview(), 700);

async function renderPreview() {
  if (!state.model) return;
  const seq = ++previewSeq;
  let request;
  try {
    request = { model: state.model.id, up: $('up-select').value, views: viewParams(), render: renderParams(), count: state.config.defaults.preview_count };
  } catch (error) { setStatus('views-count', error.message, 'error'); return; }
  const strip = $('preview-strip');
  strip.setAttribute('aria-busy', 'true');
  try {
    const data = await api('/api/preview', { method: 'POST', json: request });
    if (seq !== previewSeq) return;
    state.previewIndices = new Set(data.images.map((im) => im.index));
    strip.replaceChildren(...data.images.map((im) => h('figure', {},
      h('img', { src: im.src, alt: `Rendered view ${im.index}: azimuth ${deg(im.azimuth)}, polar ${deg(im.polar)}`, width: 112, height: 112 }),
      h('figcaption', { text: `#${im.index} · az ${deg(im.azimuth)} · polar ${deg(im.polar)}` }))));
    state.cameras = data.cameras.map((c) => c.slice(0, 3));
    viewer.setCameras(state.cameras, cameraColor, state.previewIndices);
    viewer.showCameras($('show-cameras').checked);
  } catch (error) {
    if (seq === previewSeq) strip.replaceChildren(h('p', { class: 'hint error', text: `Preview failed: ${error.message}` }));
  } finally {
    strip.removeAttribute('aria-busy');
  }
}

// -- networks and target ----------------------------------------------------------------------------

function availabilityBadge(availability) {
  const a = String(availability || '');
  if (a === 'present') return h('span', { class: 'badge present', text: 'weights on disk' });
  if (a === 'would download') return h('span', { class: 'badge download', title: 'The weights are not on disk: the job downloads them, and fails offline', text: 'would download' });
  return h('span', { class: 'badge missing', title: a, text: a || 'unknown' });
}

async function loadNetworks() {
  const { networks } = await api('/api/networks');
  state.networks = networks;
  const list = $('network-list');
  list.replaceChildren(...networks.map((n) => {
    const id = `net-${n.name.replace(/[^A-Za-z0-9_-]/g, '_')}`;
    return h('div', { class: 'net-row', 'data-name': `${n.name} ${n.display_name}`.toLowerCase() },
      h('input', { type: 'checkbox', id, value: n.name, checked: state.config.defaults.networks.includes(n.name), onchange: onNetworksChanged }),
      h('label', { for: id }, n.display_name, ' ', h('span', { class: 'sub', text: `${n.name} · ${n.input_size} px · ${n.label_set}` })),
      availabilityBadge(n.availability));
  }));
  onNetworksChanged();
}

function selectedNetworks() {
  return [...$('network-list').querySelectorAll('input[type=checkbox]:checked')].map((c) => c.value);
}

async function onNetworksChanged() {
  updateRunSummary();
  const first = selectedNetworks()[0];
  if (!first) { $('target-options').replaceChildren(); return; }
  try {
    if (!state.labels.has(first)) state.labels.set(first, await api(`/api/networks/${encodeURIComponent(first)}/labels`));
    const info = state.labels.get(first);
    $('target-options').replaceChildren(...info.labels.map((label) => h('option', { value: label })));
    $('target').placeholder = info.hierarchy ? 'e.g. frying pan, or a WordNet word such as dog' : 'e.g. frying pan';
  } catch (error) {
    alertBox(`Labels of ${first}: ${error.message}`);
  }
  checkTarget();
}

const checkTarget = debounce(async () => {
  const target = $('target').value.trim();
  const network = selectedNetworks()[0];
  const input = $('target');
  if (!target) {
    input.removeAttribute('aria-invalid');
    setStatus('target-status', 'The class the object is. Several names separated by commas count together.');
    return;
  }
  if (!network) return;
  try {
    const data = await api(`/api/targets?network=${encodeURIComponent(network)}&target=${encodeURIComponent(target)}`);
    if (!data.ok) {
      input.setAttribute('aria-invalid', 'true');
      setStatus('target-status', data.error, 'error');
      return;
    }
    input.setAttribute('aria-invalid', 'false');
    const classes = data.classes || [];
    const how = [...new Set((data.matches || []).map((m) => (m.how === 'hyponym' ? `below ${m.via}` : m.how === 'synonym' ? `synonym of ${m.via}` : m.how)))];
    const shown = classes.slice(0, 8).join(', ') + (classes.length > 8 ? `, and ${classes.length - 8} more` : '');
    setStatus('target-status', `→ ${classes.length} class${classes.length === 1 ? '' : 'es'}: ${shown}${how.length ? ` (${how.join('; ')})` : ''}`, 'ok');
  } catch (error) {
    setStatus('target-status', error.message, 'error');
  }
}, 300);

// -- negatives --------------------------------------------------------------------------------------

async function loadNegatives(checkId) {
  const checked = new Set([...document.querySelectorAll('#negative-sets input:checked')].map((c) => c.value));
  if (!state.negativeSets.length) checked.add('bundled');
  if (checkId) checked.add(checkId);
  const { sets } = await api('/api/negatives');
  state.negativeSets = sets;
  $('negative-sets').replaceChildren(...sets.map((s) => {
    const id = `neg-${s.id}`;
    return h('div', { class: 'check-row' },
      h('input', { type: 'checkbox', id, value: s.id, checked: checked.has(s.id), onchange: () => updateRunSummary() }),
      h('label', { for: id, text: s.kind === 'bundled' ? s.name : `${s.name} (${s.n_images})` }));
  }));
  updateRunSummary();
}

function renderNegativeModels() {
  const box = $('negative-models');
  const checked = new Set([...box.querySelectorAll('input:checked')].map((c) => c.value));
  const others = state.models.filter((m) => m.id !== state.model?.id);
  if (!others.length) {
    box.replaceChildren(h('p', { class: 'hint', text: 'Upload another model to use its views as negatives.' }));
    return;
  }
  box.replaceChildren(...others.map((m) => {
    const id = `negm-${m.id}`;
    return h('div', { class: 'check-row' },
      h('input', { type: 'checkbox', id, value: m.id, checked: checked.has(m.id), onchange: () => updateRunSummary() }),
      h('label', { for: id, text: `${m.name} (up ${m.up})` }));
  }));
}

async function uploadNegatives(files) {
  if (!files.length) return;
  let set = null;
  try {
    for (const [i, file] of files.entries()) {
      setStatus('negative-status', `Adding ${file.name} (${i + 1}/${files.length})…`);
      const path = set ? `/api/negatives/${encodeURIComponent(set.id)}` : '/api/negatives';
      set = await api(`${path}?name=${encodeURIComponent(file.name)}`, { method: 'POST', body: file });
    }
    const skipped = set.skipped?.length ? ` (skipped, not images: ${set.skipped.slice(0, 5).join(', ')})` : '';
    setStatus('negative-status', `New set ${set.name}: ${set.n_images} images${skipped}`, 'ok');
  } catch (error) {
    setStatus('negative-status', `Refused: ${error.message}${set ? ` (the set ${set.name} keeps the ${set.n_images} images before it)` : ''}`, 'error');
  } finally {
    $('negative-files').value = '';
    await loadNegatives(set?.id);
  }
}

function selectedNegatives() {
  return [...document.querySelectorAll('#negative-sets input:checked')].map((c) => c.value);
}

function selectedNegativeModels() {
  return [...document.querySelectorAll('#negative-models input:checked')].map((c) => {
    const model = state.models.find((m) => m.id === c.value);
    return { model: c.value, up: model?.up || state.config.defaults.up };
  });
}

// -- running ----------------------------------------------------------------------------------------

let lastViewCount = null;

function updateRunSummary(nViews) {
  if (nViews !== undefined) lastViewCount = nViews;
  const networks = selectedNetworks();
  const sets = selectedNegatives();
  const photos = state.negativeSets.filter((s) => sets.includes(s.id)).reduce((a, s) => a + s.n_images, 0);
  const models = selectedNegativeModels().length;
  const evaluation = sets.length > 0 || models > 0;
  const views = lastViewCount === null ? '…' : lastViewCount;
  const what = `${views} views × ${networks.length} network${networks.length === 1 ? '' : 's'}`;
  const against = evaluation ? ` against ${photos} photo${photos === 1 ? '' : 's'}${models ? ` and the views of ${models} other model${models === 1 ? '' : 's'}` : ''}` : ' (no negatives: labels only)';
  $('run-summary').textContent = `${evaluation ? 'Evaluation' : 'Classification'}: ${what}${against}.`;
  $('run-button').textContent = evaluation ? 'Run evaluation' : 'Run classification';
  $('run-button').disabled = networks.length === 0 || !state.model;
}

async function submitJob(event) {
  event.preventDefault();
  let request;
  try {
    request = {
      model: state.model?.id, up: $('up-select').value, views: viewParams(), render: renderParams(),
      networks: selectedNetworks(), target: $('target').value.trim() || null, negatives: selectedNegatives(),
      negative_models: selectedNegativeModels(), bootstrap: Math.round(numberField('bootstrap')),
    };
  } catch (error) { setStatus('run-status', error.message, 'error'); return; }
  if (!request.networks.length) { setStatus('run-status', 'Choose at least one network.', 'error'); return; }
  const button = $('run-button');
  button.disabled = true;
  setStatus('run-status', '');
  try {
    const job = await api('/api/jobs', { method: 'POST', json: request });
    state.ownJobs.add(job.id);
    updateJob(job);
    follow(job.id);
    setStatus('run-status', 'Queued: follow it under Jobs.', 'ok');
  } catch (error) {
    setStatus('run-status', `Not started: ${error.message}`, 'error');
    alertBox(`The job was not started: ${error.message}`);
  } finally {
    updateRunSummary();
  }
}

function follow(jobId) {
  if (state.streams.has(jobId)) return;
  const source = new EventSource(`/api/jobs/${encodeURIComponent(jobId)}/events`);
  state.streams.set(jobId, source);
  source.addEventListener('job', (event) => {
    const job = JSON.parse(event.data);
    updateJob(job);
    if (['done', 'failed', 'cancelled'].includes(job.status)) stopFollowing(jobId);
  });
  source.onerror = () => { stopFollowing(jobId); poll(jobId); };
}

function stopFollowing(jobId) {
  state.streams.get(jobId)?.close();
  state.streams.delete(jobId);
}

async function poll(jobId) {
  try {
    const job = await api(`/api/jobs/${encodeURIComponent(jobId)}`);
    updateJob(job);
    if (!['done', 'failed', 'cancelled'].includes(job.status)) setTimeout(() => poll(jobId), 1000);
  } catch (error) {
    alertBox(`Lost track of a job: ${error.message}`);
  }
}

function updateJob(job) {
  const before = state.jobs.get(job.id);
  state.jobs.set(job.id, job);
  renderJobs();
  if (job.id === state.sceneJob) showSceneProgress(job);
  if (job.status === 'done' && before?.status !== 'done' && state.ownJobs.has(job.id)) {
    if (job.kind === 'scene') openSceneResult(job.id);
    else { openJobResult(job.id); loadRuns(); }
  }
  if (job.status === 'failed' && before?.status !== 'failed' && state.ownJobs.has(job.id)) {
    alertBox(`The job “${job.title}” failed: ${job.error}`);
  }
}

function jobStage(job) {
  if (job.status === 'failed') return job.error;
  if (job.status === 'queued') return 'Waiting for the jobs before it';
  if (job.status === 'cancelled') return 'Cancelled';
  if (job.status === 'done') return `Finished in ${((job.finished - job.started) || 0).toFixed(1)} s`;
  if (job.cancel_requested) return 'Cancelling…';
  return job.stage ? `${job.stage} — ${job.done}/${job.total}` : 'Starting (loading the network and the model)…';
}

function renderJobs() {
  const list = $('jobs');
  const jobs = [...state.jobs.values()].sort((a, b) => b.created - a.created);
  if (!jobs.length) { list.replaceChildren(h('li', { class: 'empty', text: 'No jobs yet. Set up a run and press Run.' })); return; }
  list.replaceChildren(...jobs.map((job) => {
    const active = job.status === 'running' || job.status === 'queued';
    return h('li', { class: 'job', 'data-job': job.id, 'data-status': job.status },
      h('span', { class: 'job-title', text: job.title }),
      h('span', { class: `state ${job.status}`, text: job.status }),
      job.status === 'running' ? h('progress', { max: Math.max(1, job.total), value: job.done, 'aria-label': `Progress of ${job.title}` }) : null,
      h('span', { class: `job-stage ${job.status === 'failed' ? 'error' : ''}`, text: jobStage(job) }),
      h('div', { class: 'job-actions' },
        job.status === 'done' ? h('button', { type: 'button', class: 'small', onclick: () => (job.kind === 'scene' ? openSceneResult(job.id) : openJobResult(job.id)), text: 'Show result' }) : null,
        active ? h('button', { type: 'button', class: 'small danger', onclick: () => cancelJob(job.id), text: 'Cancel' }) : null));
  }));
}

async function cancelJob(jobId) {
  try { updateJob(await api(`/api/jobs/${encodeURIComponent(jobId)}`, { method: 'DELETE' })); } catch (error) { alertBox(error.message); }
}

async function loadJobs() {
  const { jobs } = await api('/api/jobs');
  for (const job of jobs) {
    state.jobs.set(job.id, job);
    if (job.status === 'running' || job.status === 'queued') follow(job.id);
  }
  renderJobs();
}

// -- results ----------------------------------------------------------------------------------------

async function openJobResult(jobId) {
  try { showResult(await api(`/api/jobs/${encodeURIComponent(jobId)}/result`)); } catch (error) { alertBox(`Result: ${error.message}`); }
}

async function openRun(runId) {
  try { showResult(await api(`/api/runs/${encodeURIComponent(runId)}`)); } catch (error) { alertBox(`Run ${runId}: ${error.message}`); }
}

function showResult(result) {
  state.result = result;
  $('results-empty').hidden = true;
  $('results-body').hidden = false;
  const kind = result.kind === 'evaluation' ? `Evaluation ${result.id}` : `Classification${result.id ? ` ${result.id}` : ''}`;
  const first = result.networks[0];
  const negatives = first?.evaluation ? `, ${first.evaluation.n_negatives} negatives` : '';
  $('results-meta').textContent = `${kind} · model ${result.model} · ${result.target ? `target “${result.target}”` : 'no target'} · ${first?.n_views ?? 0} views${negatives}`;
  $('downloads').replaceChildren(...Object.entries(result.downloads || {}).map(([what, url]) =>
    h('a', { href: url, download: '', text: { 'result.json': 'JSON', 'table.csv': 'Table CSV', 'views.csv': 'Views CSV', 'report.html': 'HTML report' }[what] || what })));
  $('result-network').replaceChildren(...result.networks.map((n, i) => h('option', { value: i, text: `${n.display_name} (${n.network})` })));
  $('result-network').parentElement.hidden = result.networks.length < 2;
  $('tab-threshold').disabled = result.kind !== 'evaluation';
  renderPaperTable(result);
  selectNetwork(0);
  const tab = document.querySelector('[role=tab][aria-selected=true]');
  if (tab?.disabled) selectTab($('tab-summary'));
  $('results-section').scrollIntoView({ block: 'start' });
  $('results-section').focus({ preventScroll: true });
}

function selectNetwork(i) {
  state.block = state.result.networks[i];
  const e = state.block.evaluation;
  state.threshold = e ? e.summary.best.threshold : null;
  renderAggregations();
  renderThreshold();
  renderViews();
  if (isTabShown('tab-sphere')) renderSphere();
}

function targetClasses() {
  return new Set(state.block?.target?.classes || state.block?.evaluation?.target_classes || []);
}

function renderPaperTable(result) {
  const box = $('paper-table');
  if (result.kind === 'evaluation') {
    const rows = result.table.map((r) => h('tr', {},
      h('td', { text: r.network }),
      h('td', { class: 'num' }, pctValue(r.overall_success_pct), r.overall_success_ci_pct ? h('span', { class: 'ci', text: `${r.overall_success_ci_pct.map((x) => x.toFixed(1)).join('–')} %` }) : null),
      h('td', { class: 'num' }, pctValue(r.view_success_pct), r.view_success_ci_pct ? h('span', { class: 'ci', text: `${r.view_success_ci_pct.map((x) => x.toFixed(1)).join('–')} %` }) : null),
      h('td', { class: 'num', text: num(r.threshold, 4) }),
      h('td', { text: r.labeling })));
    box.replaceChildren(h('div', { class: 'table-wrap' }, h('table', { id: 'result-table' },
      h('caption', { class: 'visually-hidden', text: 'Networks ranked by overall success' }),
      h('thead', {}, h('tr', {}, ['Network', 'Overall success', 'Classification success of the views', 'Acceptance threshold', 'Most common labeling']
        .map((t, i) => h('th', { scope: 'col', class: i && i < 4 ? 'num' : '', text: t })))),
      h('tbody', {}, rows))),
    h('p', { class: 'hint', text: 'Overall success: the maximal accuracy over thresholds; view success: the TPR at that threshold. Intervals: 95 % bootstrap (views resampled in azimuth blocks).' }));
    return;
  }
  const rows = result.networks.map((n) => h('tr', {},
    h('td', { text: n.network }), h('td', { text: n.label }), h('td', { text: n.labels.majority.label }), h('td', { text: n.labels.soft.label }),
    h('td', { text: n.labels.log.label }), h('td', { class: 'num', text: n.target ? pct(n.target.top1_share) : '–' })));
  const labelHeader = `Label (${result.networks[0]?.aggregation ?? 'default'})`;
  box.replaceChildren(h('div', { class: 'table-wrap' }, h('table', { id: 'result-table' },
    h('thead', {}, h('tr', {}, ['Network', labelHeader, 'Most common labeling', 'Soft vote', 'Log vote', 'Target top-1 share'].map((t, i) => h('th', { scope: 'col', class: i === 5 ? 'num' : '', text: t })))),
    h('tbody', {}, rows))),
  h('p', { class: 'hint', text: 'A classification without negatives: labels only. Add negatives for the paper\'s table and the threshold curves.' }));
}

function renderAggregations() {
  const b = state.block;
  const targets = targetClasses();
  const majorityVotes = b.votes.find(([label]) => label === b.labels.majority.label)?.[1] ?? 0;
  const detail = (name, vote) => (name === 'majority' ? `${majorityVotes}/${b.n_views} views (${pct(vote.score)})`
    : `score ${num(vote.score)}, margin ${num(vote.margin)}`);
  $('aggregations').replaceChildren(...Object.entries(b.labels).map(([name, vote]) => h('div', {
    class: `agg ${targets.has(vote.label) ? 'match' : ''} ${name === b.aggregation ? 'default' : ''}`, 'data-aggregation': name,
    title: vote.title },
  h('div', { class: 'name', text: `${name}${name === b.aggregation ? ' (the label)' : ''}` }),
  h('div', { class: 'value', text: vote.label }), h('div', { class: 'detail', text: detail(name, vote) }))));
  $('votes').replaceChildren(...b.votes.slice(0, 10).map(([label, count]) => bar(label, count / b.n_views, `${count}`, targets.has(label))));
  const polar = b.target?.top1_share_by_polar;
  $('polar-bars').replaceChildren(...(polar ? Object.entries(polar).map(([p, share]) => bar(`polar ${p}°`, share, pct(share, 0), true))
    : [h('p', { class: 'hint', text: 'Give a target class to see how often each ring of the sphere gets it right.' })]));
}

function bar(label, fraction, value, target) {
  return h('div', { class: 'bar-row' },
    h('span', { class: 'bar-label', title: label, text: label }),
    h('span', { class: 'bar-track', 'aria-hidden': 'true' }, (() => { const f = h('span', { class: `bar-fill ${target ? 'target' : ''}` }); f.style.width = `${Math.max(0, Math.min(1, fraction)) * 100}%`; f.style.display = 'block'; return f; })()),
    h('span', { class: 'bar-value', text: value }));
}

// -- threshold --------------------------------------------------------------------------------------

function scoreDomain(e) {
  const positives = [...state.block.views.score, ...e.negative_scores].filter((s) => s > 0);
  const smallest = positives.length ? Math.min(...positives) : 1e-4;
  return Math.max(-8, Math.min(-2, Math.floor(Math.log10(smallest))));
}

function counts(t) {
  const pos = state.block.views.score, neg = state.block.evaluation.negative_scores;
  const tp = pos.filter((s) => s >= t).length, fp = neg.filter((s) => s >= t).length;
  const fn = pos.length - tp, tn = neg.length - fp;
  const ratio = (a, b) => (b ? a / b : null);
  return { tp, fn, tn, fp, accuracy: ratio(tp + tn, pos.length + neg.length), tpr: ratio(tp, pos.length), fnr: ratio(fn, pos.length), tnr: ratio(tn, neg.length), fpr: ratio(fp, neg.length) };
}

function renderThreshold() {
  const e = state.block.evaluation;
  $('threshold-empty').hidden = Boolean(e);
  $('threshold-body').hidden = !e;
  if (!e) return;
  state.lo = scoreDomain(e);
  const sweep = e.sweep;
  const lo = 10 ** state.lo;
  state.charts = [
    new ThresholdChart($('chart-accuracy'), [{ name: 'accuracy', color: '#2453a6', values: sweep.accuracy }], sweep.thresholds, lo, 'Accuracy against the threshold'),
    new ThresholdChart($('chart-rates'), [
      { name: 'TPR', color: '#1e7d4f', values: sweep.tpr }, { name: 'FPR', color: '#b42318', values: sweep.fpr },
      { name: 'TNR', color: '#2453a6', values: sweep.tnr, dash: '5 3' }, { name: 'FNR', color: '#e07a1f', values: sweep.fnr, dash: '5 3' },
    ], sweep.thresholds, lo, 'TPR, FPR, TNR and FNR against the threshold'),
  ];
  for (const chart of state.charts) chart.setBest(e.summary.best.threshold);
  setThreshold(e.summary.best.threshold);
}

function sliderToThreshold(v) {
  return 10 ** (state.lo + (v / 1000) * (0 - state.lo));
}

function thresholdToSlider(t) {
  const v = (Math.log10(Math.max(t, 10 ** state.lo)) - state.lo) / (0 - state.lo);
  return Math.round(Math.max(0, Math.min(1, v)) * 1000);
}

function setThreshold(t, { fromSlider = false } = {}) {
  state.threshold = t;
  if (!fromSlider) $('threshold-slider').value = String(thresholdToSlider(t));
  $('threshold-value').value = Number(t.toPrecision(4));
  $('threshold-slider').setAttribute('aria-valuetext', `threshold ${t.toPrecision(3)}`);
  for (const chart of state.charts) chart.setCursor(t);
  const c = counts(t);
  const box = (key, label, value) => h('div', { class: `count ${key}`, id: `count-${key}` }, h('div', { class: 'k', text: label }), h('div', { class: 'v', text: value }));
  $('counts').replaceChildren(
    box('tp', 'TP (views accepted)', c.tp), box('fn', 'FN (views rejected)', c.fn), box('tn', 'TN (negatives rejected)', c.tn), box('fp', 'FP (negatives accepted)', c.fp),
    box('accuracy', 'Accuracy', pct(c.accuracy)), box('tpr', 'TPR', pct(c.tpr)), box('fpr', 'FPR', pct(c.fpr)), box('tnr', 'TNR', pct(c.tnr)), box('fnr', 'FNR', pct(c.fnr)));
  renderFooling();
  if ($('view-filter').value === 'rejected') renderViews();
  if (isTabShown('tab-sphere') && $('sphere-mode').value === 'accepted') renderSphere();
}

function renderFooling() {
  const e = state.block.evaluation;
  if (!e) return;
  const order = e.negative_scores.map((s, i) => [s, i]).sort((a, b) => b[0] - a[0]).slice(0, 8);
  $('fooling').replaceChildren(...order.map(([score, i]) => {
    const item = e.negative_items[i];
    const accepted = score >= state.threshold;
    return h('figure', { class: accepted ? 'fail' : '' },
      h('img', { src: `/api/runs/${encodeURIComponent(item.run)}/images/${item.index}`, alt: `Negative ${item.name}`, loading: 'lazy', width: 110, height: 110 }),
      h('figcaption', {}, h('span', { class: 'label', text: item.name }), `score ${num(score)}${accepted ? ' · accepted (FP)' : ''}`));
  }));
}

// -- views ------------------------------------------------------------------------------------------

function renderViews() {
  const b = state.block;
  if (!b) return;
  const v = b.views;
  const filter = $('view-filter');
  filter.querySelector('[value=fail]').disabled = !v.hit;
  filter.querySelector('[value=rejected]').disabled = !b.evaluation;
  if (filter.selectedOptions[0]?.disabled) filter.value = 'all';
  $('view-sort').querySelector('[value=score]').disabled = !v.score;
  if ($('view-sort').selectedOptions[0]?.disabled) $('view-sort').value = 'index';
  let indices = [...Array(b.n_views).keys()];
  if (filter.value === 'fail') indices = indices.filter((i) => !v.hit[i]);
  if (filter.value === 'rejected') indices = indices.filter((i) => v.score[i] < state.threshold);
  if ($('view-sort').value === 'score') indices.sort((a, c) => v.score[a] - v.score[c]);
  $('view-count').textContent = `Showing ${indices.length} of ${b.n_views} views`;
  const grid = $('view-grid');
  if (!indices.length) {
    grid.replaceChildren(h('p', { class: 'empty', text: 'No view matches this filter.' }));
    return;
  }
  grid.replaceChildren(...indices.map((i) => {
    const fail = v.hit ? !v.hit[i] : false;
    const alt = `View ${i}, azimuth ${deg(v.azimuth[i])}, polar ${deg(v.polar[i])}: ${v.top1[i]}`;
    return h('figure', { class: v.hit ? (fail ? 'fail' : 'hit') : '', 'data-view': i },
      b.thumbnails ? h('img', { src: `/api/runs/${encodeURIComponent(b.views_run)}/images/${i}`, alt, loading: 'lazy', width: 130, height: 130 })
        : h('div', { class: 'thumb-placeholder', text: 'no thumbnail' }),
      h('figcaption', {}, h('span', { class: 'label', text: v.top1[i] }),
        `p ${num(v.top1_p[i], 2)}${v.score ? ` · score ${num(v.score[i], 2)}` : ''} · az ${deg(v.azimuth[i])} · polar ${deg(v.polar[i])}`));
  }));
}

// -- sphere -----------------------------------------------------------------------------------------

async function renderSphere() {
  const b = state.block;
  if (!b) return;
  if (!state.sphereViewer) state.sphereViewer = new Viewer($('sphere-viewer'));
  const viewerNow = state.sphereViewer;
  const v = b.views;
  const mode = $('sphere-mode');
  mode.querySelector('[value=score]').disabled = !v.score;
  mode.querySelector('[value=hit]').disabled = !v.hit;
  mode.querySelector('[value=accepted]').disabled = !b.evaluation;
  if (mode.selectedOptions[0]?.disabled) mode.value = [...mode.options].find((o) => !o.disabled)?.value || 'agree';
  let colorOf, legend;
  if (!v.score) {
    const majority = b.labels.majority.label;
    colorOf = (i) => (v.top1[i] === majority ? GREEN : RED);
    legend = [h('span', { class: 'swatch' }), ` top-1 is “${majority}”   `, h('span', { class: 'swatch' }), ' another label'];
  } else if (mode.value === 'score') {
    colorOf = (i) => viridis(v.score[i]);
    legend = ['score 0 ', h('span', { class: 'ramp score' }), ' 1'];
  } else if (mode.value === 'accepted') {
    colorOf = (i) => (v.score[i] >= state.threshold ? GREEN : RED);
    legend = [h('span', { class: 'swatch' }), ` accepted at ${num(state.threshold)}   `, h('span', { class: 'swatch' }), ' rejected'];
  } else {
    colorOf = (i) => (v.hit[i] ? GREEN : RED);
    legend = [h('span', { class: 'swatch' }), ' top-1 is the target   ', h('span', { class: 'swatch' }), ' another label'];
  }
  const swatches = legend.filter((x) => x instanceof HTMLElement && x.classList.contains('swatch'));
  if (swatches[0]) swatches[0].style.background = '#1e9952';
  if (swatches[1]) swatches[1].style.background = '#cc2919';
  $('sphere-legend').replaceChildren(...legend);
  viewerNow.setCameras(v.direction, colorOf);
  viewerNow.resize();
  const modelId = state.result.model_id;
  const up = b.up || state.models.find((m) => m.id === modelId)?.up || state.config.defaults.up;
  if (modelId && state.sphereModelId !== `${modelId}@${up}`) {
    state.sphereModelId = `${modelId}@${up}`;
    try { await viewerNow.setModel(`/api/models/${encodeURIComponent(modelId)}/preview.glb?up=${encodeURIComponent(up)}`); } catch { /* the dots still show */ }
  }
}

// -- tabs -------------------------------------------------------------------------------------------

function isTabShown(id) {
  return $(id).getAttribute('aria-selected') === 'true' && !$('results-body').hidden;
}

function selectTab(tab) {
  for (const t of document.querySelectorAll('[role=tab]')) {
    const on = t === tab;
    t.setAttribute('aria-selected', String(on));
    t.tabIndex = on ? 0 : -1;
    $(t.getAttribute('aria-controls')).hidden = !on;
  }
  if (tab.id === 'tab-sphere') renderSphere();
}

function tabKeys(event) {
  const tabs = [...document.querySelectorAll('[role=tab]:not(:disabled)')];
  const i = tabs.indexOf(event.target);
  const next = { ArrowRight: i + 1, ArrowLeft: i - 1, Home: 0, End: tabs.length - 1 }[event.key];
  if (next === undefined) return;
  event.preventDefault();
  const tab = tabs[(next + tabs.length) % tabs.length];
  tab.focus();
  selectTab(tab);
}

// -- past runs --------------------------------------------------------------------------------------

async function loadRuns() {
  const box = $('runs');
  try {
    const { runs } = await api('/api/runs');
    if (!runs.length) { box.replaceChildren(h('p', { class: 'empty', text: 'No runs in the store yet. Finished jobs appear here.' })); return; }
    box.replaceChildren(h('div', { class: 'table-wrap' }, h('table', { id: 'runs-table' },
      h('thead', {}, h('tr', {}, ['When', 'Kind', 'Model', 'Networks', 'Target', 'Label', 'Success', ''].map((t) => h('th', { scope: 'col', text: t })))),
      h('tbody', {}, runs.map((r) => h('tr', { 'data-run': r.id },
        h('td', { text: new Date(r.created).toLocaleString() }),
        h('td', { text: r.kind === 'evaluation' ? 'evaluation' : 'views' }),
        h('td', { text: r.model }),
        h('td', { text: (r.networks || []).join(', ') }),
        h('td', { text: r.target || '–' }),
        h('td', { text: r.label || '–' }),
        h('td', { class: 'num', text: r.overall_success_pct != null ? pctValue(r.overall_success_pct) : '–' }),
        h('td', {}, h('button', { type: 'button', class: 'small', onclick: () => openRun(r.id), 'aria-label': `Open run ${r.id}`, text: 'Open' }))))))));
  } catch (error) {
    box.replaceChildren(h('p', { class: 'hint error', text: `The store cannot be read: ${error.message}` }));
  }
}

// -- past studies -----------------------------------------------------------------------------------

const duration = (s) => (s === null || s === undefined ? '–' : s < 90 ? `${s.toFixed(1)} s` : `${(s / 60).toFixed(1)} min`);

function studyBest(best) {
  if (!best.length) return '–';
  return h('ul', { class: 'study-best' }, best.map((b) => h('li', {},
    h('span', { class: 'net', text: b.network }), ' ',
    h('span', { class: 'num', text: pct(b.accuracy) }),
    b.n != null ? h('span', { class: 'ci', text: `${b.correct}/${b.n}, views ${b.views}, render ${b.render}` }) : null,
    b.interval && b.interval.low != null && b.interval.high != null
      ? h('span', { class: 'ci', text: `(95 % CI ${(100 * b.interval.low).toFixed(1)}–${(100 * b.interval.high).toFixed(1)} %)` }) : null)));
}

async function loadStudies() {
  const box = $('studies');
  try {
    const { studies } = await api('/api/studies');
    if (!studies.length) { box.replaceChildren(h('p', { class: 'empty', text: 'No studies in the store yet. Finished studies appear here.' })); return; }
    box.replaceChildren(h('div', { class: 'table-wrap' }, h('table', { id: 'studies-table' },
      h('thead', {}, h('tr', {}, ['When', 'Study', 'Tasks', 'Failed', 'Best accuracy (majority)', 'Took', ''].map((t) => h('th', { scope: 'col', text: t })))),
      h('tbody', {}, studies.map((s) => h('tr', { 'data-study': s.id },
        h('td', { text: new Date(s.created).toLocaleString() }),
        h('td', { text: s.name }),
        h('td', { class: 'num', text: String(s.n_tasks) }),
        h('td', { class: `num ${s.n_failed ? 'error' : ''}`, text: String(s.n_failed) }),
        h('td', {}, studyBest(s.best)),
        h('td', { class: 'num', text: duration(s.duration_s) }),
        h('td', {}, s.report_exists
          ? h('a', { class: 'report-link', href: s.report_url, target: '_blank', rel: 'noopener noreferrer', 'aria-label': `Open the report of study ${s.name} in a new tab`, text: 'Open report' })
          : h('span', { class: 'hint', text: 'report missing' }))))))));
  } catch (error) {
    box.replaceChildren(h('p', { class: 'hint error', text: `The store cannot be read: ${error.message}` }));
  }
}

// -- scenes ---------------------------------------------------------------------------------------

function setMode(mode) {
  document.body.dataset.mode = mode;
  $('mode-object').setAttribute('aria-pressed', String(mode !== 'scene'));
  $('mode-scene').setAttribute('aria-pressed', String(mode === 'scene'));
  if (mode === 'scene') {
    if (!state.sceneViewer) {
      state.sceneViewer = new SceneViewer($('scene-viewer'));
      bindScenePicking(state.sceneViewer);
    }
    state.sceneViewer.resize();
  } else {
    viewer.resize();
  }
}

function describeScene(s) {
  if (s.kind === 'sample') return s.available ? 'A simulated scan (one fixed depth camera), made by the first job that picks it.' : 'Needs the realscan suite\'s scans: pip install \'viewvote[bench]\'.';
  const i = s.info || {};
  const parts = [];
  if (i.n_points) parts.push(`${i.n_points.toLocaleString()} points`);
  if (i.n_files > 1) parts.push(`${i.n_files} scans`);
  if (i.extent) parts.push(`${i.extent.map((x) => x.toFixed(2)).join(' × ')} (file units)`);
  if (s.files?.length) parts.push(s.files.join(', '));
  return parts.join(' · ') || 'Uploaded scene';
}

async function loadScenes(selectId) {
  const { scenes } = await api('/api/scenes');
  state.scenes = scenes;
  const groups = [['sample', 'Sample scenes'], ['upload', 'Your scenes']];
  $('scene-select').replaceChildren(...groups.map(([kind, label]) => {
    const items = scenes.filter((s) => s.kind === kind);
    return items.length ? h('optgroup', { label }, items.map((s) => h('option', { value: s.id, text: s.available ? s.name : `${s.name} (not installed)`, disabled: !s.available }))) : null;
  }).filter(Boolean));
  const keep = selectId || $('scene-select').value || scenes.find((s) => s.available)?.id;
  if (keep) $('scene-select').value = keep;
  showSceneInfo();
}

function showSceneInfo() {
  const scene = state.scenes.find((s) => s.id === $('scene-select').value);
  $('scene-info').textContent = scene ? describeScene(scene) : 'No scene.';
}

async function uploadScene(file) {
  if (!file) return;
  const mb = (file.size / 1048576).toFixed(1);
  const limit = state.config?.limits?.max_upload_bytes;
  if (limit && file.size > limit) {
    setStatus('scene-upload-status', `${file.name} is ${mb} MB; the limit is ${(limit / 1048576).toFixed(0)} MB.`, 'error');
    return;
  }
  setStatus('scene-upload-status', `Uploading and reading ${file.name} (${mb} MB)…`);
  try {
    const entry = await api(`/api/scenes?name=${encodeURIComponent(file.name)}`, { method: 'POST', body: file });
    await loadScenes(entry.id);
    setStatus('scene-upload-status', `Uploaded ${entry.name}: ${describeScene(entry)}`, 'ok');
  } catch (error) {
    setStatus('scene-upload-status', `Upload refused: ${error.message}`, 'error');
  } finally {
    $('scene-file').value = '';
  }
}

function sceneSettings() {
  const settings = {
    support: $('scene-support').value,
    networks: [$('scene-network').value],
    azimuth_step: numberField('scene-azimuth-step'),
    polar_step: numberField('scene-polar-step'),
    max_polar: numberField('scene-max-polar'),
    min_points: Math.round(numberField('scene-min-points')),
  };
  const words = $('scene-vocabulary').value.split(',').map((w) => w.trim()).filter(Boolean);
  if (words.length) settings.vocabulary = words;
  return settings;
}

async function submitScene(event) {
  event.preventDefault();
  let request;
  try {
    request = { scene: $('scene-select').value, settings: sceneSettings() };
  } catch (error) { setStatus('scene-run-status', error.message, 'error'); return; }
  if (!request.scene) { setStatus('scene-run-status', 'Choose or upload a scene.', 'error'); return; }
  $('scene-run').disabled = true;
  setStatus('scene-run-status', '');
  try {
    const job = await api('/api/scene-jobs', { method: 'POST', json: request });
    state.ownJobs.add(job.id);
    state.sceneJob = job.id;
    updateJob(job);
    follow(job.id);
  } catch (error) {
    setStatus('scene-run-status', `Not started: ${error.message}`, 'error');
    $('scene-run').disabled = false;
  }
}

function showSceneProgress(job) {
  const bar = $('scene-progress');
  const active = job.status === 'running' || job.status === 'queued';
  bar.hidden = !active;
  bar.max = Math.max(1, job.total);
  bar.value = job.done;
  $('scene-run').disabled = active;
  setStatus('scene-run-status', jobStage(job), job.status === 'failed' ? 'error' : job.status === 'done' ? 'ok' : '');
}

async function openSceneResult(jobId) {
  try {
    const result = await api(`/api/jobs/${encodeURIComponent(jobId)}/result`);
    setMode('scene');
    await showSceneResult(jobId, result);
  } catch (error) { alertBox(`Scene result: ${error.message}`); }
}

const rgbCss = (c) => `rgb(${c[0]}, ${c[1]}, ${c[2]})`;

function swatch(color) {
  const s = h('span', { class: 'swatch', 'aria-hidden': 'true' });
  s.style.background = rgbCss(color);
  return s;
}

const DOWNLOAD_NAMES = { 'scene.json': 'scene.json', 'scene_labels.ply': 'Labelled PLY', 'scene.png': 'Picture', 'objects.png': 'Views sheet' };

async function showSceneResult(jobId, result) {
  state.sceneResult = result;
  state.sceneJobId = jobId;
  const p = result.points;
  const viewer = state.sceneViewer;
  $('scene-meta').textContent = `${result.scene} · ${result.n_points.toLocaleString()} points · support: ${result.support.kind} · ${result.n_objects} object${result.n_objects === 1 ? '' : 's'} · ${result.networks.join(', ')}, ${result.aggregation} vote`;
  $('scene-downloads').replaceChildren(...Object.entries(result.downloads || {}).map(([what, url]) =>
    h('a', { href: url, download: '', text: DOWNLOAD_NAMES[what] || what })));
  $('scene-legend').replaceChildren(
    ...p.label_names.map((name, i) => h('span', {}, swatch(p.label_colors[i]), name)),
    h('span', {}, swatch([170, 170, 170]), 'support'), h('span', {}, swatch([215, 215, 215]), 'no object'));
  $('scene-points').textContent = 'Loading the points…';
  $('scene-objects').replaceChildren();
  $('scene-object').replaceChildren(h('h2', { text: 'Object' }), h('p', { class: 'empty', text: 'Click an object in the 3D view (or in the list) to see its views and votes.' }));
  $('scene-section').scrollIntoView({ block: 'start' });
  let points = null;
  if (viewer.ok) {
    viewer.clearScene();
    try {
      // as many points as the canvas has pixels, the first of the server's order (every prefix keeps every object)
      points = await fetchPoints(`/api/jobs/${encodeURIComponent(jobId)}/points.bin`, p, viewer.pixelBudget());
    } catch (error) {
      alertBox(`Scene points: ${error.message}`);
    }
    if (state.sceneJobId !== jobId) return;  // another result was opened meanwhile
    if (points) viewer.setScene(points, p.label_colors, result.objects);
    else viewer.render();
    viewer.showBoxes($('scene-boxes').checked);
    viewer.showScanColors($('scene-scan-colors').checked);
  }
  const full = result.downloads?.['scene_labels.ply'];
  const shown = points ? points.count : 0;
  $('scene-points').replaceChildren(
    `Showing ${shown.toLocaleString()} of ${result.n_points.toLocaleString()} points. `,
    full ? h('a', { href: full, download: '', id: 'scene-full-cloud', text: `Download the full cloud (PLY, ${result.n_points.toLocaleString()} points, with objects and labels)` }) : '');
  $('scene-points').dataset.shown = String(shown);
  $('scene-objects').replaceChildren(...result.objects.map((o) => h('li', {},
    h('button', { type: 'button', class: 'small', 'data-object': o.id, 'aria-pressed': 'false', onclick: () => selectSceneObject(o.id) },
      swatch(o.color), `${o.id}: ${o.label} (${num(o.confidence, 2)})`))));
  if (!result.objects.length) $('scene-objects').replaceChildren(h('li', { class: 'empty', text: (result.notes || []).join(' ') || 'No objects found on the support.' }));
  placeObjectMarks();
}

/** Each object's button knows where the object is on the canvas (its box centre, CSS pixels), for tests and tools. */
function placeObjectMarks() {
  const positions = state.sceneViewer?.screenPositions() || new Map();
  for (const button of $('scene-objects').querySelectorAll('button[data-object]')) {
    const at = positions.get(Number(button.dataset.object));
    if (at) { button.dataset.x = at[0].toFixed(1); button.dataset.y = at[1].toFixed(1); }
  }
}

function bindScenePicking(sceneViewer) {
  if (!sceneViewer.ok) return;
  const canvas = sceneViewer.renderer.domElement;
  let down = null;
  canvas.addEventListener('pointerdown', (e) => { down = [e.clientX, e.clientY]; });
  canvas.addEventListener('pointerup', (e) => {
    if (!down || Math.hypot(e.clientX - down[0], e.clientY - down[1]) > 4) { down = null; return; }
    down = null;
    const id = sceneViewer.pick(e.clientX, e.clientY);
    if (id !== null) selectSceneObject(id);
  });
  sceneViewer.controls.addEventListener('change', debounce(placeObjectMarks, 100));
}

function selectSceneObject(id) {
  const result = state.sceneResult;
  const o = result?.objects.find((x) => x.id === id);
  if (!o) return;
  state.sceneViewer?.select(id);
  for (const b of $('scene-objects').querySelectorAll('button[data-object]')) b.setAttribute('aria-pressed', String(Number(b.dataset.object) === id));
  const size = o.box.size.map((x) => (100 * x).toFixed(1)).join(' × ');
  const facts = h('ul', { class: 'object-facts' },
    h('li', { text: `confidence ${num(o.confidence)} (margin ${num(o.margin)}), ${result.aggregation} vote` }),
    h('li', { text: `segmentation confidence ${num(o.segmentation_confidence, 2)}` }),
    h('li', { text: `${o.n_points.toLocaleString()} points, box ${size} cm` }),
    h('li', { text: `approach from above: grasp width ${(100 * o.approach.grasp_width).toFixed(1)} cm` }),
    o.vocabulary_word ? h('li', { text: `vocabulary word: ${o.vocabulary_word}` }) : null);
  const topk = h('table', { class: 'scene-table', id: 'scene-object-topk' },
    h('caption', { class: 'visually-hidden', text: 'Top classes by mean probability' }),
    h('thead', {}, h('tr', {}, h('th', { scope: 'col', text: 'Top classes' }), h('th', { scope: 'col', class: 'num', text: 'Mean probability' }))),
    h('tbody', {}, o.top_k.map((t) => h('tr', {}, h('td', { text: t.label }), h('td', { class: 'num', text: num(t.mean_probability, 3) })))));
  const votes = h('table', { class: 'scene-table', id: 'scene-object-votes' },
    h('caption', { class: 'visually-hidden', text: 'The label of each aggregation' }),
    h('thead', {}, h('tr', {}, ['Aggregation', 'Label', 'Score'].map((t, i) => h('th', { scope: 'col', class: i === 2 ? 'num' : '', text: t })))),
    h('tbody', {}, Object.entries(o.aggregations).map(([name, a]) => h('tr', { 'data-aggregation': name, title: a.title },
      h('td', { text: `${name}${name === result.aggregation ? ' (the label)' : ''}` }), h('td', { text: a.label }), h('td', { class: 'num', text: num(a.score) })))));
  const views = h('div', { class: 'object-views', id: 'scene-object-views' }, o.views.map((v, i) => {
    const alt = `View ${i} of object ${o.id}, azimuth ${deg(v.azimuth)}, polar ${deg(v.polar)}: ${v.top1}`;
    return h('figure', { class: v.top1 === o.label ? 'hit' : '', 'data-view': i },
      i < o.n_thumbnails ? h('img', { src: `/api/jobs/${encodeURIComponent(state.sceneJobId)}/objects/${o.id}/views/${i}`, alt, loading: 'lazy', width: 96, height: 96 }) : null,
      h('figcaption', {}, h('span', { class: 'label', text: v.top1 }), `p ${num(v.top1_p, 2)} · az ${deg(v.azimuth)} · po ${deg(v.polar)}`));
  }));
  $('scene-object').replaceChildren(
    h('h2', { text: `Object ${o.id}` }),
    h('p', { class: 'object-head', id: 'scene-object-label' }, swatch(o.color), o.label),
    facts, topk, h('h3', { text: 'Votes per aggregation' }), votes,
    h('h3', { text: `Its ${o.views.length} views, each with its top-1` }), views);
}

// -- start ------------------------------------------------------------------------------------------

let viewer;

const LAYOUT_NAMES = { grid: 'Azimuth × polar grid', fibonacci: 'Even (Fibonacci) sphere' };

function fillSelect(id, values, selected, names = {}) {
  $(id).replaceChildren(...values.map((v) => h('option', { value: v, text: names[v] ?? v, selected: v === selected })));
}

function bindEvents() {
  $('setup-form').addEventListener('submit', submitJob);
  $('model-select').addEventListener('change', (e) => selectModel(e.target.value));
  $('up-select').addEventListener('change', async () => { await showModel(); schedulePreview(); });
  $('model-file').addEventListener('change', (e) => uploadModel(e.target.files[0]));
  const zone = $('drop-zone');
  zone.addEventListener('dragover', (e) => { e.preventDefault(); zone.classList.add('dragging'); });
  zone.addEventListener('dragleave', () => zone.classList.remove('dragging'));
  zone.addEventListener('drop', (e) => { e.preventDefault(); zone.classList.remove('dragging'); uploadModel(e.dataTransfer.files[0]); });
  $('layout').addEventListener('change', () => {
    const grid = $('layout').value === 'grid';
    for (const n of document.querySelectorAll('.grid-only')) n.hidden = !grid;
    for (const n of document.querySelectorAll('.fib-only')) n.hidden = grid;
  });
  for (const id of ['layout', 'azimuth-step', 'polar-step', 'n-views', 'max-polar']) $(id).addEventListener('input', () => { updateCameras(); schedulePreview(); });
  for (const id of ['layout', 'projection', 'light', 'crop', 'image-size']) $(id).addEventListener('change', () => schedulePreview());
  $('image-size').addEventListener('input', () => { try { renderParams(); } catch { /* marked invalid */ } });
  $('render-preview').addEventListener('click', () => renderPreview());
  $('reset-view').addEventListener('click', () => viewer.resetView());
  $('show-cameras').addEventListener('change', (e) => viewer.showCameras(e.target.checked));
  $('network-filter').addEventListener('input', (e) => {
    const q = e.target.value.trim().toLowerCase();
    for (const row of $('network-list').children) row.hidden = Boolean(q) && !row.dataset.name?.includes(q);
  });
  $('target').addEventListener('input', () => {
    state.autoTarget = null;
    setStatus('target-status', 'Checking…');
    checkTarget();
  });
  $('negative-files').addEventListener('change', (e) => uploadNegatives([...e.target.files]));
  $('result-network').addEventListener('change', (e) => selectNetwork(Number(e.target.value)));
  for (const tab of document.querySelectorAll('[role=tab]')) {
    tab.addEventListener('click', () => selectTab(tab));
    tab.addEventListener('keydown', tabKeys);
  }
  $('threshold-slider').addEventListener('input', (e) => setThreshold(sliderToThreshold(Number(e.target.value)), { fromSlider: true }));
  $('threshold-value').addEventListener('change', (e) => {
    const t = Number(e.target.value);
    if (Number.isFinite(t) && t >= 0 && t <= 1) setThreshold(t); else e.target.value = Number(state.threshold.toPrecision(4));
  });
  $('threshold-best').addEventListener('click', () => setThreshold(state.block.evaluation.summary.best.threshold));
  $('view-filter').addEventListener('change', renderViews);
  $('view-sort').addEventListener('change', renderViews);
  $('sphere-mode').addEventListener('change', renderSphere);
  $('refresh-runs').addEventListener('click', loadRuns);
  $('refresh-studies').addEventListener('click', loadStudies);
  $('mode-object').addEventListener('click', () => setMode('object'));
  $('mode-scene').addEventListener('click', () => setMode('scene'));
  $('scene-form').addEventListener('submit', submitScene);
  $('scene-select').addEventListener('change', showSceneInfo);
  $('scene-file').addEventListener('change', (e) => uploadScene(e.target.files[0]));
  $('scene-boxes').addEventListener('change', (e) => state.sceneViewer?.showBoxes(e.target.checked));
  $('scene-scan-colors').addEventListener('change', (e) => state.sceneViewer?.showScanColors(e.target.checked));
  $('scene-reset-view').addEventListener('click', () => { state.sceneViewer?.resetView(); placeObjectMarks(); });
}

function applySceneDefaults(config) {
  const scene = config.defaults.scene;
  fillSelect('scene-support', config.scene_supports, scene.support);
  $('scene-azimuth-step').value = scene.azimuth_step;
  $('scene-polar-step').value = scene.polar_step;
  $('scene-max-polar').value = scene.max_polar;
  $('scene-min-points').value = scene.min_points;
}

function fillSceneNetworks() {
  const preferred = state.config.defaults.scene.networks[0];
  fillSelect('scene-network', state.networks.map((n) => n.name), preferred,
    Object.fromEntries(state.networks.map((n) => [n.name, `${n.display_name} (${n.name})`])));
}

// The form's starting values and bounds come from the server (the settings dataclasses), never from the page.
function applyDefaults(config) {
  const { defaults, render, limits } = config;
  const views = defaults.views;
  $('azimuth-step').value = views.azimuth_step;
  $('polar-step').value = views.polar_step;
  $('n-views').value = views.n_views;
  $('n-views').max = limits.max_views;
  $('max-polar').value = views.max_polar;
  $('crop').checked = render.crop;
  $('bootstrap').value = defaults.bootstrap;
  $('bootstrap').max = limits.max_bootstrap;
}

async function start() {
  viewer = new Viewer($('viewer'));
  bindEvents();
  try {
    state.config = await api('/api/config');
  } catch (error) {
    alertBox(error.message);
    return;
  }
  fillSelect('layout', state.config.layouts, state.config.defaults.views.layout, LAYOUT_NAMES);
  applyDefaults(state.config);
  fillSelect('up-select', state.config.up_axes, state.config.defaults.up);
  fillSelect('projection', state.config.projections, state.config.render.projection);
  fillSelect('light', state.config.lights, state.config.render.light);
  $('image-size').max = state.config.limits.max_image_size;
  applySceneDefaults(state.config);
  const results = await Promise.allSettled([loadModels(), loadNegatives(), loadJobs(), loadRuns(), loadStudies(), loadScenes()]);
  for (const r of results) if (r.status === 'rejected') alertBox(r.reason.message);
  if (state.models[0]) await selectModel($('model-select').value);
  updateCameras();
  try { await loadNetworks(); fillSceneNetworks(); } catch (error) { $('network-list').replaceChildren(h('p', { class: 'hint error', text: error.message })); }
  document.body.dataset.ready = 'true';
}

start();

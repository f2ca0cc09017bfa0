// The 3D views of the page: the normalised model (Z up, inside the unit sphere, as viewvote
// renders it) with the camera positions of the view sphere drawn around it.
import * as THREE from './vendor/three/three.module.js';
import { OrbitControls } from './vendor/three/addons/controls/OrbitControls.js';
import { GLTFLoader } from './vendor/three/addons/loaders/GLTFLoader.js';

const CAMERA_RADIUS = 1.75;

/** Whether this browser can make a WebGL context (checked without three.js, so nothing is logged). */
export function webglAvailable() {
  try {
    const canvas = document.createElement('canvas');
    return Boolean(canvas.getContext('webgl2') || canvas.getContext('webgl'));
  } catch {
    return false;
  }
}

function message(container, text) {
  const note = document.createElement('div');
  note.className = 'viewer-message';
  note.textContent = text;
  container.replaceChildren(note);
}

function disposeTree(root) {
  root.traverse((node) => {
    node.geometry?.dispose();
    const materials = Array.isArray(node.material) ? node.material : node.material ? [node.material] : [];
    for (const m of materials) { m.map?.dispose(); m.dispose(); }
  });
}

export class Viewer {
  /** @param {HTMLElement} container */
  constructor(container) {
    this.container = container;
    this.ok = webglAvailable();
    if (!this.ok) {
      message(container, 'The 3D preview needs WebGL, which this browser does not offer. Everything else works.');
      return;
    }
    this.renderer = new THREE.WebGLRenderer({ antialias: true, alpha: true });
    this.renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    this.renderer.outputColorSpace = THREE.SRGBColorSpace;
    container.replaceChildren(this.renderer.domElement);
    this.renderer.domElement.setAttribute('aria-hidden', 'true');

    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(35, 16 / 9, 0.05, 50);
    this.camera.up.set(0, 0, 1);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.enableDamping = false;
    this.controls.addEventListener('change', () => this.render());

    this.scene.add(new THREE.AmbientLight(0xffffff, 1.1));
    this.headlight = new THREE.DirectionalLight(0xffffff, 2.0);
    this.camera.add(this.headlight);
    this.headlight.position.set(0.3, 0.5, 1);
    this.scene.add(this.camera);

    this.guide = this._guide();
    this.scene.add(this.guide);
    this.model = null;
    this.points = null;
    this.resetView();
    this._resize = new ResizeObserver(() => this.resize());
    this._resize.observe(container);
    this.resize();
  }

  _guide() {
    const group = new THREE.Group();
    const ring = (rotate) => {
      const curve = new THREE.EllipseCurve(0, 0, CAMERA_RADIUS, CAMERA_RADIUS, 0, 2 * Math.PI);
      const geometry = new THREE.BufferGeometry().setFromPoints(curve.getPoints(96));
      const line = new THREE.LineLoop(geometry, new THREE.LineBasicMaterial({ color: 0xb8c2d3 }));
      rotate(line);
      group.add(line);
    };
    ring(() => {});
    ring((l) => { l.rotation.x = Math.PI / 2; });
    ring((l) => { l.rotation.y = Math.PI / 2; });
    const axis = new THREE.BufferGeometry().setFromPoints([new THREE.Vector3(0, 0, -1.2), new THREE.Vector3(0, 0, 1.2)]);
    group.add(new THREE.Line(axis, new THREE.LineBasicMaterial({ color: 0x98a2b3 })));
    return group;
  }

  resetView() {
    if (!this.ok) return;
    this.camera.position.set(3.6, -4.2, 2.6);
    this.controls.target.set(0, 0, 0);
    this.controls.update();
    this.render();
  }

  resize() {
    if (!this.ok) return;
    const { clientWidth: w, clientHeight: h } = this.container;
    if (!w || !h) return;
    this.renderer.setSize(w, h, false);
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  render() {
    if (this.ok) this.renderer.render(this.scene, this.camera);
  }

  /**
   * Load a GLB (the server's normalised preview of the model); resolves when shown.
   * @param {string} url
   * @param {() => boolean} [current] false when a newer model was asked for meanwhile: this one is dropped
   */
  async setModel(url, current = () => true) {
    if (!this.ok) return;
    const gltf = await new GLTFLoader().loadAsync(url);
    if (!current()) {
      disposeTree(gltf.scene);
      return;
    }
    this.clearModel();
    this.model = gltf.scene;
    this.model.traverse((node) => {
      if (node.isMesh && node.material) node.material.side = THREE.DoubleSide;
      if (node.isPoints && node.material) node.material.size = 0.012;
    });
    this.scene.add(this.model);
    this.render();
  }

  clearModel() {
    if (!this.model) return;
    this.scene.remove(this.model);
    disposeTree(this.model);
    this.model = null;
    this.render();
  }

  /**
   * Draw one dot per camera.
   * @param {number[][]} directions unit vectors [x, y, z]
   * @param {(i: number) => number[]} colorOf RGB in 0..1 of dot i
   * @param {Set<number>} [highlight] indices drawn larger
   */
  setCameras(directions, colorOf, highlight = new Set()) {
    if (!this.ok) return;
    this.clearCameras();
    const n = directions.length;
    const size = n > 1500 ? 0.018 : n > 400 ? 0.028 : n > 120 ? 0.04 : 0.055;
    const geometry = new THREE.SphereGeometry(1, 10, 8);
    const material = new THREE.MeshBasicMaterial({ color: 0xffffff });
    const mesh = new THREE.InstancedMesh(geometry, material, n);
    const matrix = new THREE.Matrix4();
    const color = new THREE.Color();
    directions.forEach((d, i) => {
      const s = highlight.has(i) ? size * 1.9 : size;
      matrix.makeScale(s, s, s).setPosition(d[0] * CAMERA_RADIUS, d[1] * CAMERA_RADIUS, d[2] * CAMERA_RADIUS);
      mesh.setMatrixAt(i, matrix);
      const [r, g, b] = colorOf(i);
      mesh.setColorAt(i, color.setRGB(r, g, b, THREE.SRGBColorSpace));
    });
    mesh.instanceMatrix.needsUpdate = true;
    if (mesh.instanceColor) mesh.instanceColor.needsUpdate = true;
    this.points = mesh;
    this.scene.add(mesh);
    this.render();
  }

  showCameras(visible) {
    if (!this.ok) return;
    if (this.points) this.points.visible = visible;
    this.guide.visible = visible;
    this.render();
  }

  clearCameras() {
    if (!this.points) return;
    this.scene.remove(this.points);
    this.points.geometry.dispose();
    this.points.material.dispose();
    this.points.dispose();
    this.points = null;
  }
}

const BOX_EDGES = [[0, 1], [2, 3], [4, 5], [6, 7], [0, 2], [1, 3], [4, 6], [5, 7], [0, 4], [1, 5], [2, 6], [3, 7]];
const BOX_FACES = [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]];
const SUPPORT_GREY = [170, 170, 170], NO_OBJECT = [215, 215, 215];

const TYPED_ARRAYS = { int16: Int16Array, uint16: Uint16Array, uint8: Uint8Array, float32: Float32Array };

/**
 * Typed-array views (no copy, no parsing) of a scene result's binary points, as ``points.bin``
 * sends them (layout: viewvote.app.scenes): the fields one after the other, each for all the
 * points, in the order of ``header.fields``; a field starts where the one before it ends.
 * @param {ArrayBuffer} buffer the answer's bytes
 * @param {object} header the scene result's ``points`` (``fields``: name, dtype, components; ``bytes_per_point``)
 * @returns {{count: number, position: Int16Array, object: Int16Array, label: Int16Array, color: Uint8Array}}
 */
export function decodePoints(buffer, header) {
  const count = buffer.byteLength / header.bytes_per_point;
  if (!Number.isInteger(count)) throw new Error(`the points file's ${buffer.byteLength} bytes are no whole number of points`);
  const out = { count };
  let offset = 0;
  for (const field of header.fields) {
    const Type = TYPED_ARRAYS[field.dtype];
    if (!Type) throw new Error(`unknown dtype ${field.dtype} in the points file`);
    out[field.name] = new Type(buffer, offset, count * field.components);
    offset += count * field.components * Type.BYTES_PER_ELEMENT;
  }
  return out;
}

/**
 * Fetch a scene result's points for a view that can show ``budget`` of them (the server sends
 * the first ``min(budget, n_shown)`` of its order, each prefix a decimation that keeps every object).
 * @param {string} url ``/api/jobs/{id}/points.bin``
 * @param {object} header the scene result's ``points``
 * @param {number} budget
 */
export function fetchPoints(url, header, budget) {
  const n = Math.max(1, Math.min(header.n_shown, Math.floor(budget)));
  return fetch(`${url}?n=${n}`).then((r) => {
    if (!r.ok) throw new Error(`the scene's points: HTTP ${r.status}`);
    return r.arrayBuffer();
  }).then((buffer) => decodePoints(buffer, header));
}

/** sRGB 0..255 -> linear 0..1, by byte. */
const SRGB_TO_LINEAR = Float32Array.from({ length: 256 }, (_, i) => new THREE.Color().setRGB(i / 255, 0, 0, THREE.SRGBColorSpace).r);

/**
 * A labelled scene: its points coloured by their object's label (or by the scan's own colours),
 * each object's box outlined, and picking (a click on an object's points, or else inside its box,
 * names the object). The container keeps the viewer as ``container.viewer``, for tests and tools.
 */
export class SceneViewer extends Viewer {
  constructor(container) {
    super(container);
    if (!this.ok) return;
    container.viewer = this;
    this.guide.visible = false;
    this.cloud = null;
    this.data = null;            // the decoded points (decodePoints) and the label colours
    this.scanColors = false;
    this.boxes = new Map();      // object id -> { lines, hull }
    this.objectOf = null;        // point index -> object id
    this.selected = null;
    this.raycaster = new THREE.Raycaster();
    this.raycaster.params.Points.threshold = 0.012;
  }

  /** How many points the view can show: about one per pixel of its canvas (Infinity while it has no size). */
  pixelBudget() {
    if (!this.ok) return 0;
    const { width, height } = this.renderer.domElement;
    return width * height || Infinity;
  }

  /**
   * Show a scene's points and its objects' boxes.
   * @param {object} points decoded (decodePoints): position (int16, normalised), object, label, color
   * @param {number[][]} labelColors RGB 0..255 of each label
   * @param {object[]} objects each with id, box_corners (flat, 8 corners), color
   */
  setScene(points, labelColors, objects) {
    if (!this.ok) return;
    this.clearScene();
    const n = points.count;
    const geometry = new THREE.BufferGeometry();
    // int16 straight to the GPU: WebGL's normalised SHORT reads value / 32767, the view's unit frame
    geometry.setAttribute('position', new THREE.BufferAttribute(points.position, 3, true));
    this.data = { points, labelColors };
    geometry.setAttribute('color', new THREE.BufferAttribute(this._colors(), 3));
    const size = n > 100000 ? 0.006 : n > 20000 ? 0.009 : 0.014;
    this.cloud = new THREE.Points(geometry, new THREE.PointsMaterial({ size, vertexColors: true }));
    this.objectOf = points.object;
    this.scene.add(this.cloud);
    this.container.dataset.pointsShown = String(n);
    for (const o of objects) {
      const corners = [];
      for (let k = 0; k < 8; k += 1) corners.push(new THREE.Vector3(o.box_corners[3 * k], o.box_corners[3 * k + 1], o.box_corners[3 * k + 2]));
      const lines = new THREE.LineSegments(
        new THREE.BufferGeometry().setFromPoints(BOX_EDGES.flatMap(([a, b]) => [corners[a], corners[b]])),
        new THREE.LineBasicMaterial({ color: new THREE.Color().setRGB(o.color[0] / 255, o.color[1] / 255, o.color[2] / 255, THREE.SRGBColorSpace) }));
      const hullGeometry = new THREE.BufferGeometry().setFromPoints(BOX_FACES.flatMap((f) => f.map((k) => corners[k])));
      const hull = new THREE.Mesh(hullGeometry, new THREE.MeshBasicMaterial({ visible: false, side: THREE.DoubleSide }));
      lines.userData.objectId = o.id;
      hull.userData.objectId = o.id;
      this.scene.add(lines, hull);
      this.boxes.set(o.id, { lines, hull, corners, color: lines.material.color.clone() });
    }
    this.resetView();
  }

  /** The points' colours (Float32, linear): by label (grey for the support, light grey for no object), or the scan's own. */
  _colors() {
    const { points, labelColors } = this.data;
    const n = points.count;
    const colors = new Float32Array(3 * n);
    if (this.scanColors) {
      for (let i = 0; i < 3 * n; i += 1) colors[i] = SRGB_TO_LINEAR[points.color[i]];
      return colors;
    }
    const palette = labelColors.map((rgb) => rgb.map((c) => SRGB_TO_LINEAR[c]));
    const support = SUPPORT_GREY.map((c) => SRGB_TO_LINEAR[c]), none = NO_OBJECT.map((c) => SRGB_TO_LINEAR[c]);
    for (let i = 0; i < n; i += 1) {
      const label = points.label[i];
      const rgb = label >= 0 ? palette[label] : points.object[i] === -1 ? support : none;
      colors[3 * i] = rgb[0]; colors[3 * i + 1] = rgb[1]; colors[3 * i + 2] = rgb[2];
    }
    return colors;
  }

  /** Colour the points by the scan's own colours (true) or by label (false). */
  showScanColors(scan) {
    if (!this.ok) return;
    this.scanColors = Boolean(scan);
    if (!this.cloud) return;
    const attribute = this.cloud.geometry.getAttribute('color');
    attribute.array.set(this._colors());
    attribute.needsUpdate = true;
    this.render();
  }

  resetView() {
    if (!this.ok) return;
    this.camera.position.set(1.6, -2.4, 1.9);
    this.controls.target.set(0, 0, 0.1);
    this.controls.update();
    this.render();
  }

  showBoxes(visible) {
    if (!this.ok) return;
    for (const { lines } of this.boxes.values()) lines.visible = visible;
    this.render();
  }

  /** Outline the selected object's box in black (the others in their label's colour). */
  select(objectId) {
    if (!this.ok) return;
    this.selected = objectId;
    for (const [id, box] of this.boxes) box.lines.material.color.copy(id === objectId ? new THREE.Color(0x111111) : box.color);
    this.render();
  }

  /**
   * The object under a point of the page (client coordinates), or null: the nearest of the
   * objects' points under it, else the nearest box it falls in.
   */
  pick(clientX, clientY) {
    if (!this.ok || !this.cloud) return null;
    const rect = this.renderer.domElement.getBoundingClientRect();
    const ndc = new THREE.Vector2(((clientX - rect.left) / rect.width) * 2 - 1, -((clientY - rect.top) / rect.height) * 2 + 1);
    this.raycaster.setFromCamera(ndc, this.camera);
    for (const hit of this.raycaster.intersectObject(this.cloud)) {
      const id = this.objectOf[hit.index];
      if (id >= 0) return id;
    }
    const hulls = [...this.boxes.values()].map((b) => b.hull);
    const hit = this.raycaster.intersectObjects(hulls)[0];
    return hit ? hit.object.userData.objectId : null;
  }

  /** Where each object's box centre is on the canvas (CSS pixels from its top left corner), by object id. */
  screenPositions() {
    const out = new Map();
    if (!this.ok) return out;
    const rect = this.renderer.domElement.getBoundingClientRect();
    for (const [id, { corners }] of this.boxes) {
      const centre = corners.reduce((a, c) => a.add(c), new THREE.Vector3()).multiplyScalar(1 / 8).project(this.camera);
      out.set(id, [((centre.x + 1) / 2) * rect.width, ((1 - centre.y) / 2) * rect.height]);
    }
    return out;
  }

  clearScene() {
    if (this.cloud) {
      this.scene.remove(this.cloud);
      disposeTree(this.cloud);
      this.cloud = null;
    }
    for (const { lines, hull } of this.boxes.values()) {
      this.scene.remove(lines, hull);
      disposeTree(lines);
      disposeTree(hull);
    }
    this.boxes.clear();
    this.selected = null;
    this.data = null;
    delete this.container.dataset.pointsShown;
  }
}

// Small SVG charts: rates against the acceptance threshold on a log axis, with a movable cursor.
const NS = 'http://www.w3.org/2000/svg';
const W = 560, H = 310, M = { left: 46, right: 14, top: 30, bottom: 40 };

function el(name, attrs = {}, text) {
  const node = document.createElementNS(NS, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, String(v));
  if (text !== undefined) node.textContent = text;
  return node;
}

export class ThresholdChart {
  /**
   * @param {HTMLElement} container
   * @param {{name: string, color: string, values: number[], dash?: string}[]} series values per threshold
   * @param {number[]} thresholds ascending (the exact sweep)
   * @param {number} lo smallest threshold shown (> 0)
   * @param {string} title accessible name
   */
  constructor(container, series, thresholds, lo, title) {
    this.lo = Math.log10(lo);
    this.svg = el('svg', { viewBox: `0 0 ${W} ${H}`, role: 'img', 'aria-label': title });
    this.svg.append(el('title', {}, title));
    this._axes();
    for (const s of series) this._line(s, thresholds);
    this._legend(series);
    this.best = el('line', { class: 'best', y1: M.top, y2: H - M.bottom });
    this.cursor = el('line', { class: 'cursor', y1: M.top, y2: H - M.bottom });
    this.svg.append(this.best, this.cursor);
    container.replaceChildren(this.svg);
  }

  x(t) {
    const v = Math.log10(Math.max(t, 10 ** this.lo));
    return M.left + ((v - this.lo) / (0 - this.lo)) * (W - M.left - M.right);
  }

  y(v) {
    return H - M.bottom - v * (H - M.top - M.bottom);
  }

  _axes() {
    for (let i = 0; i <= 4; i++) {
      const y = this.y(i / 4);
      this.svg.append(el('line', { class: 'grid', x1: M.left, x2: W - M.right, y1: y, y2: y }));
      this.svg.append(el('text', { x: M.left - 6, y: y + 4, 'text-anchor': 'end' }, (i / 4).toFixed(2)));
    }
    for (let d = Math.ceil(this.lo); d <= 0; d++) {
      const x = this.x(10 ** d);
      this.svg.append(el('line', { class: 'grid', x1: x, x2: x, y1: M.top, y2: H - M.bottom }));
      this.svg.append(el('text', { x, y: H - M.bottom + 15, 'text-anchor': 'middle' }, d === 0 ? '1' : `1e${d}`));
    }
    this.svg.append(el('line', { class: 'axis', x1: M.left, x2: W - M.right, y1: H - M.bottom, y2: H - M.bottom }));
    this.svg.append(el('line', { class: 'axis', x1: M.left, x2: M.left, y1: M.top, y2: H - M.bottom }));
    this.svg.append(el('text', { x: (M.left + W - M.right) / 2, y: H - 6, 'text-anchor': 'middle' }, 'acceptance threshold (log scale)'));
  }

  _line(series, thresholds) {
    // The rates at threshold t_i hold for every threshold in (t_{i-1}, t_i]: a step curve.
    let d = '';
    let prevX = M.left;
    thresholds.forEach((t, i) => {
      const x = this.x(t), y = this.y(series.values[i]);
      d += (i === 0 ? `M${prevX},${y}` : `L${prevX},${y}`) + `L${x},${y}`;
      prevX = x;
    });
    this.svg.append(el('path', { d, fill: 'none', stroke: series.color, 'stroke-width': 2, 'stroke-dasharray': series.dash || 'none' }));
  }

  _legend(series) {
    if (series.length < 2) return;
    series.forEach((s, i) => {
      const x = M.left + 4 + i * 80, y = 12;
      this.svg.append(el('line', { x1: x, x2: x + 18, y1: y, y2: y, stroke: s.color, 'stroke-width': 3, 'stroke-dasharray': s.dash || 'none' }));
      this.svg.append(el('text', { x: x + 23, y: y + 4 }, s.name));
    });
  }

  setCursor(t) {
    const x = this.x(t);
    this.cursor.setAttribute('x1', x);
    this.cursor.setAttribute('x2', x);
  }

  setBest(t) {
    const x = this.x(t);
    this.best.setAttribute('x1', x);
    this.best.setAttribute('x2', x);
  }
}

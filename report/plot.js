// The page's own plots: SVG lines or points against linear or log axes, a cursor, clicks and hovers.
// The run report uses them where uPlot is not inlined (or with #plain=1), the sweep report always.
const StaggerPlot = (function () {
  const NS = 'http://www.w3.org/2000/svg';
  const palette = ['#1c7ed6', '#e8590c', '#2f9e44', '#ae3ec9', '#f08c00', '#0c8599', '#c2255c', '#5c940d', '#495057'];

  function el(name, attrs, parent) {
    const e = document.createElementNS(NS, name);
    for (const k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  }

  function fmt(v) {
    if (v === 0) return '0';
    const a = Math.abs(v);
    if (a >= 1e4 || a < 1e-3) return v.toExponential(0).replace('e+', 'e');
    return String(Number(v.toPrecision(3)));
  }

  function linearTicks(lo, hi, count) {
    const span = hi - lo;
    const raw = span / count;
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const r = raw / mag;
    const step = (r < 1.5 ? 1 : r < 3 ? 2 : r < 7 ? 5 : 10) * mag;
    const out = [];
    for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
    return out;
  }

  function logTicks(lo, hi) {
    const a = Math.floor(Math.log10(lo)), b = Math.ceil(Math.log10(hi));
    const every = Math.max(1, Math.ceil((b - a) / 6));
    const out = [];
    for (let e = a; e <= b; e += every) out.push(Math.pow(10, e));
    return out;
  }

  // The range of the plotted values of one axis: [lo, hi], widened where it is a single value.
  function range(values, log) {
    let lo = Infinity, hi = -Infinity;
    for (const v of values) {
      if (v < lo) lo = v;
      if (v > hi) hi = v;
    }
    if (!isFinite(lo)) return log ? [0.1, 10] : [0, 1];
    if (hi === lo) return log ? [lo / 10, hi * 10] : [lo - (Math.abs(lo) || 1) * 0.5, hi + (Math.abs(hi) || 1) * 0.5];
    if (log) return [Math.pow(10, Math.floor(Math.log10(lo))), Math.pow(10, Math.ceil(Math.log10(hi)))];
    return [lo, hi];
  }

  // opts: {title, xlabel, ylabel, xlog, ylog, width, height, series: [{name, x, y, points}], onClick(x), onHover(s, i)}
  function create(container, opts) {
    const W = opts.width || 560, H = opts.height || 230, L = 64, R = 12, T = 34, B = 36;
    const wrap = document.createElement('div');
    wrap.className = 'plot';
    container.appendChild(wrap);
    const svg = el('svg', {viewBox: '0 0 ' + W + ' ' + H, width: W, height: H, class: 'svgplot', 'data-title': opts.title}, wrap);
    const ok = (v, log) => v !== null && v !== undefined && isFinite(v) && (!log || v > 0);
    const xs = [], ys = [];
    for (const s of opts.series) {
      for (let i = 0; i < s.x.length; i++) {
        if (ok(s.x[i], opts.xlog) && ok(s.y[i], opts.ylog)) {
          xs.push(s.x[i]);
          ys.push(s.y[i]);
        }
      }
    }
    const [x0, x1] = range(xs, opts.xlog), [y0, y1] = range(ys, opts.ylog);
    const tx = v => (opts.xlog ? Math.log10(v) : v), ty = v => (opts.ylog ? Math.log10(v) : v);
    const fx = v => L + ((tx(v) - tx(x0)) / (tx(x1) - tx(x0))) * (W - L - R);
    const fy = v => H - B - ((ty(v) - ty(y0)) / (ty(y1) - ty(y0))) * (H - T - B);
    const xticks = opts.xlog ? logTicks(x0, x1) : linearTicks(x0, x1, 6);
    const yticks = opts.ylog ? logTicks(y0, y1) : linearTicks(y0, y1, 5);
    for (const v of xticks) {
      if (v < x0 * (1 - 1e-9) || v > x1 * (1 + 1e-9)) continue;
      el('line', {x1: fx(v), x2: fx(v), y1: T, y2: H - B, class: 'grid'}, svg);
      el('text', {x: fx(v), y: H - B + 14, 'text-anchor': 'middle'}, svg).textContent = fmt(v);
    }
    for (const v of yticks) {
      if (v < Math.min(y0, y1) - 1e-12 * Math.abs(y1 - y0) || v > y1 + 1e-9 * Math.abs(y1 - y0)) continue;
      el('line', {x1: L, x2: W - R, y1: fy(v), y2: fy(v), class: 'grid'}, svg);
      el('text', {x: L - 4, y: fy(v) + 4, 'text-anchor': 'end'}, svg).textContent = fmt(v);
    }
    el('rect', {x: L, y: T, width: W - L - R, height: H - T - B, class: 'frame'}, svg);
    el('text', {x: L, y: 13, class: 'title'}, svg).textContent = opts.title;
    el('text', {x: (L + W - R) / 2, y: H - 4, 'text-anchor': 'middle'}, svg).textContent = opts.xlabel || '';
    el('text', {x: 12, y: (T + H - B) / 2, 'text-anchor': 'middle', transform: 'rotate(-90 12 ' + (T + H - B) / 2 + ')'}, svg)
      .textContent = opts.ylabel || '';
    let legendX = L;
    opts.series.forEach((s, k) => {
      const color = s.color || palette[k % palette.length];
      if (opts.series.length > 1) {
        const t = el('text', {x: legendX, y: 27, style: 'fill: ' + color}, svg);
        t.textContent = s.name;
        legendX += 10 + 6.5 * s.name.length;
      }
      if (s.points) {
        s.x.forEach((x, i) => {
          if (!ok(x, opts.xlog) || !ok(s.y[i], opts.ylog)) return;
          const c = el('circle', {cx: fx(x), cy: fy(s.y[i]), r: 5, fill: color, class: 'sweep-point'}, svg);
          if (s.ids) c.setAttribute('data-index', s.ids[i]);
          const title = el('title', {}, c);
          title.textContent = s.name + ': ' + fmt(x) + ', ' + fmt(s.y[i]);
          if (opts.onHover) c.addEventListener('mouseenter', () => opts.onHover(s, i, c));
        });
      }
      // The line, broken where a value cannot be plotted.
      let pts = [];
      const flush = () => {
        if (pts.length > 1) el('polyline', {points: pts.join(' '), fill: 'none', stroke: color, 'stroke-width': 1.5}, svg);
        pts = [];
      };
      s.x.forEach((x, i) => {
        if (ok(x, opts.xlog) && ok(s.y[i], opts.ylog)) pts.push(fx(x).toFixed(2) + ',' + fy(s.y[i]).toFixed(2));
        else flush();
      });
      flush();
    });
    const cursor = el('line', {x1: -10, x2: -10, y1: T, y2: H - B, class: 'cursor'}, svg);
    if (opts.onClick) {
      svg.addEventListener('click', ev => {
        const r = svg.getBoundingClientRect();
        const px = ((ev.clientX - r.left) * W) / r.width;
        const u = tx(x0) + ((px - L) / (W - L - R)) * (tx(x1) - tx(x0));
        opts.onClick(opts.xlog ? Math.pow(10, u) : u);
      });
    }
    return {
      svg: svg,
      setCursor: x => {
        const p = ok(x, opts.xlog) ? fx(x) : -10;
        cursor.setAttribute('x1', p);
        cursor.setAttribute('x2', p);
      },
    };
  }

  return {create: create, fmt: fmt, palette: palette, el: el};
})();

// A run's report: the mechanism drawn from the world positions the coordinator computed per row
// (STAGGER_DATA.frames.xy, in the order of STAGGER_DATA.points), play, pause, a time slider with the
// events marked, speed, and plots against time linked to the slider. URL hash: #t=0.5 shows the frame
// nearest t = 0.5 s, paused; #plain=1 draws the plots with the page's own SVG even where uPlot is inlined;
// #view=1 shows the picture alone.
// After each frame the drawn coordinates, read back from the SVG, are written into #drawn (for tests).
(function () {
  const D = STAGGER_DATA;
  const F = D.frames;
  const N = F.t.length;
  const params = new URLSearchParams(location.hash.replace(/^#/, ''));
  const useUplot = typeof uPlot !== 'undefined' && params.get('plain') !== '1';
  // #view=1: the picture alone (the browser test's screenshots compare only the drawing).
  if (params.get('view') === '1') document.body.classList.add('view-only');
  const el = StaggerPlot.el;
  const nc = D.constraints.length;

  const app = document.getElementById('app');
  app.innerHTML =
    '<section id="view"><div><svg id="mechanism" preserveAspectRatio="xMidYMid meet"></svg>' +
    '<div id="controls"><button id="play" type="button">Pause</button><span id="time"></span>' +
    '<label>speed <select id="speed"><option>0.1</option><option>0.25</option><option>0.5</option>' +
    '<option selected>1</option><option>2</option><option>4</option></select> x</label></div>' +
    '<div id="slider-wrap"><input id="slider" type="range" min="0" max="' + (N - 1) + '" step="1" value="0">' +
    '<div id="ticks"></div></div></div>' +
    '<div id="side"><p id="active"></p><p id="event-note"></p><p id="frames-note"></p></div></section>' +
    '<section id="plots"></section>';
  const svg = document.getElementById('mechanism');
  const slider = document.getElementById('slider');

  // ---- the view: the box of every point over the run, padded ----
  let [bx0, by0, bx1, by1] = D.box.map(v => (v === null ? 0 : v));
  const size = Math.max(bx1 - bx0, by1 - by0, 0.1);
  const pad = 0.12 * size;
  bx0 -= pad; by0 -= pad; bx1 += pad; by1 += pad;
  svg.setAttribute('viewBox', bx0 + ' ' + -by1 + ' ' + (bx1 - bx0) + ' ' + (by1 - by0));
  const world = el('g', {transform: 'scale(1,-1)'}, svg);  // world coordinates, y up
  const u = Math.max(bx1 - bx0, by1 - by0) / 70;  // the size of a joint's mark
  const layers = {};
  for (const name of ['guide', 'ground', 'spring', 'body', 'mark', 'joint']) layers[name] = el('g', {}, world);
  const nonScaling = {'vector-effect': 'non-scaling-stroke'};
  const attrs = (a, more) => Object.assign({}, nonScaling, a, more || {});

  // ---- one SVG element per shape, updated per frame ----
  const drawers = [];
  const grounds = [];  // ground marks, placed per frame: a ground point on a path (at_t) moves
  const xy = (frame, p) => [F.xy[frame][2 * p], F.xy[frame][2 * p + 1]];
  const pts = list => list.map(p => p[0] + ',' + p[1]).join(' ');
  const bodyColors = StaggerPlot.palette;
  let bodyCount = 0;
  for (const s of D.shapes) {
    const active = set => (s.c !== undefined ? set[s.c] : s.f !== undefined ? set[nc + s.f] : 1) === 1;
    if (s.type === 'ground') {
      const node = el('path', attrs({class: 'ground'}), layers.ground);
      const place = f => {
        const [x, y] = xy(f, s.p);
        node.setAttribute('d', 'M' + x + ',' + y + ' l' + -u + ',' + -1.7 * u + ' h' + 2 * u + ' z');
      };
      place(0);
      grounds.push(place);
    } else if (s.type === 'body') {
      const color = bodyColors[bodyCount++ % bodyColors.length];
      const node = s.pts.length === 1 ?
        el('circle', attrs({class: 'body-dot', r: u, fill: color, 'data-name': s.name}), layers.body) :
        el(s.closed ? 'polygon' : 'polyline', attrs({class: 'body', stroke: color, 'data-name': s.name}), layers.body);
      drawers.push({kind: 'body', name: s.name, node: node, draw: f => {
        if (s.pts.length === 1) {
          const [x, y] = xy(f, s.pts[0]);
          node.setAttribute('cx', x);
          node.setAttribute('cy', y);
        } else {
          node.setAttribute('points', pts(s.pts.map(p => xy(f, p))));
        }
      }});
    } else if (s.type === 'pivot' || s.type === 'revolute') {
      const node = el('circle', attrs({class: s.type === 'pivot' ? 'pivot' : 'joint', r: 0.6 * u, 'data-name': s.name}), layers.joint);
      const p = s.type === 'pivot' ? s.p : s.a;
      drawers.push({kind: 'joint', name: s.name, node: node, active: active, draw: f => {
        const [x, y] = xy(f, p);
        node.setAttribute('cx', x);
        node.setAttribute('cy', y);
      }});
    } else if (s.type === 'slider') {
      const [x0, y0, dx, dy] = s.line;
      const len = Math.hypot(dx, dy) || 1, ex = dx / len, ey = dy / len, far = 20 * size;
      el('line', attrs({class: 'guide', x1: x0 - far * ex, y1: y0 - far * ey, x2: x0 + far * ex, y2: y0 + far * ey}), layers.guide);
      const node = el('polygon', attrs({class: 'slider-block', 'data-name': s.name}), layers.joint);
      drawers.push({kind: 'slider', name: s.name, node: node, active: active, draw: f => {
        const [x, y] = xy(f, s.p);
        const a = 1.4 * u, b = 0.8 * u;
        node.setAttribute('points', pts([[x - a * ex - b * ey, y - a * ey + b * ex], [x + a * ex - b * ey, y + a * ey + b * ex],
                                         [x + a * ex + b * ey, y + a * ey - b * ex], [x - a * ex + b * ey, y - a * ey - b * ex]]));
        node.setAttribute('data-x', x);
        node.setAttribute('data-y', y);
      }});
    } else if (s.type === 'distance' || s.type === 'spring') {
      const node = el('polyline', attrs({class: s.type, 'data-name': s.name}), layers.spring);
      drawers.push({kind: s.type, name: s.name, node: node, active: active, draw: f => {
        const [ax, ay] = xy(f, s.a), [bx, by] = xy(f, s.b);
        if (s.type === 'distance') {
          node.setAttribute('points', pts([[ax, ay], [bx, by]]));
          return;
        }
        // A zigzag of 12 teeth, 0.8 u wide, with straight ends.
        const dx = bx - ax, dy = by - ay, len = Math.hypot(dx, dy) || 1, nx = -dy / len, ny = dx / len;
        const list = [[ax, ay]];
        for (let i = 0; i <= 24; i++) {
          const t = 0.1 + (0.8 * i) / 24, w = i === 0 || i === 24 ? 0 : (i % 2 ? 0.8 : -0.8) * u;
          list.push([ax + t * dx + w * nx, ay + t * dy + w * ny]);
        }
        list.push([bx, by]);
        node.setAttribute('points', pts(list));
      }});
    } else if (s.type === 'lock' || s.type === 'driven' || s.type === 'torsion') {
      const node = s.type === 'torsion' ? el('circle', attrs({class: 'torsion', r: 1.5 * u, 'data-name': s.name}), layers.mark) :
        el('rect', attrs({class: s.type, width: 1.3 * u, height: 1.3 * u, 'data-name': s.name}), layers.mark);
      drawers.push({kind: s.type, name: s.name, node: node, active: active, draw: f => {
        const [x, y] = xy(f, s.p);
        if (s.type === 'torsion') {
          node.setAttribute('cx', x);
          node.setAttribute('cy', y);
        } else {
          node.setAttribute('x', x + 0.7 * u);
          node.setAttribute('y', y + 0.7 * u);
        }
      }});
    } else if (s.type === 'knife') {
      const node = el('line', attrs({class: 'knife', 'data-name': s.name}), layers.mark);
      const angles = D.angles[s.name];
      drawers.push({kind: 'knife', name: s.name, node: node, active: active, draw: f => {
        const [x, y] = xy(f, s.p), th = angles[f], c = 2.5 * u * Math.cos(th), sn = 2.5 * u * Math.sin(th);
        node.setAttribute('x1', x - c); node.setAttribute('y1', y - sn);
        node.setAttribute('x2', x + c); node.setAttribute('y2', y + sn);
      }});
    } else if (s.type === 'load') {
      const node = el('polyline', attrs({class: 'load', 'data-name': s.name, fill: 'none'}), layers.mark);
      const len = Math.hypot(s.dir[0], s.dir[1]) || 1, ex = s.dir[0] / len, ey = s.dir[1] / len;
      drawers.push({kind: 'load', name: s.name, node: node, active: active, draw: f => {
        const [x, y] = xy(f, s.p), L = 5 * u, hx = x + L * ex, hy = y + L * ey;
        node.setAttribute('points', pts([[x, y], [hx, hy], [hx - u * ex - 0.6 * u * ey, hy - u * ey + 0.6 * u * ex], [hx, hy],
                                         [hx - u * ex + 0.6 * u * ey, hy - u * ey - 0.6 * u * ex]]));
      }});
    }
  }

  // ---- the slider, its event ticks, the text beside the picture ----
  const ticks = document.getElementById('ticks');
  for (const e of D.events) {
    const tick = document.createElement('div');
    tick.className = 'tick';
    tick.style.left = (100 * e.frame) / Math.max(1, N - 1) + '%';
    tick.title = e.names.replace(/;/g, ', ') + ' at t = ' + F.t[e.frame] + ' s';
    tick.setAttribute('data-frame', e.frame);
    tick.addEventListener('click', () => seek(e.frame));
    ticks.appendChild(tick);
  }
  document.getElementById('frames-note').textContent = D.rows_kept === D.rows_total ?
    N + ' rows of trajectory.csv, every one drawn.' :
    D.rows_kept + ' of the ' + D.rows_total + ' rows of trajectory.csv drawn (every k-th, and every row where an event fires).';

  // ---- the plots, against t, with a cursor at the frame's time ----
  const plots = [];
  const plotsEl = document.getElementById('plots');
  const S = D.series;
  const specs = [{title: 'max |Phi| over the active rows', ylabel: 'max |Phi|', log: true, series: [{name: 'max |Phi|', y: S.max_abs_phi}]},
                 {title: 'passes per step', ylabel: 'passes', series: [{name: 'passes', y: S.passes}]},
                 {title: 'lambda per row', ylabel: 'lambda', series: Object.keys(S.lambda).map(k => ({name: k, y: S.lambda[k]}))}];
  if (S.energy_drift) specs.push({title: 'energy drift E - E(0)', ylabel: 'J', series: [{name: 'E - E0', y: S.energy_drift}]});
  if (S.dt) specs.push({title: 'time between rows (steps vary)', ylabel: 's', series: [{name: 'dt', y: S.dt}]});
  if (S.cond_s && S.cond_s.some(v => v > 0)) specs.push({title: 'cond(S) per step', ylabel: 'cond(S)', log: true, series: [{name: 'cond(S)', y: S.cond_s}]});
  if (D.events.length) specs.push({title: 'active constraint rows', ylabel: 'rows', series: [{name: 'rows', y: S.active_rows}]});
  const nearest = t => {
    let lo = 0, hi = N - 1;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (F.t[mid] < t) lo = mid + 1; else hi = mid;
    }
    return lo > 0 && Math.abs(F.t[lo - 1] - t) <= Math.abs(F.t[lo] - t) ? lo - 1 : lo;
  };
  // At most 7 decades on a log axis (uPlot's own splits put 9 lines in each).
  const decades = (lo, hi) => {
    const a = Math.floor(Math.log10(lo)), b = Math.ceil(Math.log10(hi)), every = Math.max(1, Math.ceil((b - a) / 6));
    const out = [];
    for (let e = a; e <= b; e += every) out.push(Math.pow(10, e));
    return out;
  };
  for (const spec of specs) {
    if (useUplot) {
      const box = document.createElement('div');
      box.className = 'plot';
      box.setAttribute('data-title', spec.title);
      plotsEl.appendChild(box);
      // uPlot lays the chart out after its constructor returns: the cursor is placed again on each draw.
      const line = document.createElement('div');
      line.className = 'tcursor';
      let cursorT = F.t[0];
      const place = u => { line.style.left = u.valToPos(cursorT, 'x') + 'px'; };
      const data = [F.t].concat(spec.series.map(s => (spec.log ? s.y.map(v => (v > 0 ? v : null)) : s.y)));
      const chart = new uPlot({
        title: spec.title, width: 560, height: 230, hooks: {draw: [place]},
        scales: {x: {time: false}, y: spec.log ? {distr: 3, log: 10} : {}},
        series: [{label: 't (s)'}].concat(spec.series.map((s, k) => ({label: s.name, stroke: StaggerPlot.palette[k % 9], width: 1.5}))),
        axes: [{label: 't (s)'}, Object.assign({label: spec.ylabel, size: 64,
                values: (u, splits) => splits.map(v => (v === null ? '' : StaggerPlot.fmt(v)))},
                spec.log ? {splits: (u, i, lo, hi) => decades(lo, hi)} : {})],
      }, data, box);
      chart.over.appendChild(line);
      chart.over.addEventListener('click', () => {
        if (chart.cursor.left >= 0) seek(nearest(chart.posToVal(chart.cursor.left, 'x')));
      });
      plots.push({setCursor: t => { cursorT = t; place(chart); }});
    } else {
      plots.push(StaggerPlot.create(plotsEl, {title: spec.title, xlabel: 't (s)', ylabel: spec.ylabel, ylog: spec.log,
        series: spec.series.map(s => ({name: s.name, x: F.t, y: s.y})), onClick: t => seek(nearest(t))}));
    }
  }
  document.body.setAttribute('data-plots', useUplot ? 'uplot' : 'svg');

  // ---- drawing a frame ----
  let frame = -1;
  const timeEl = document.getElementById('time'), activeEl = document.getElementById('active');
  const eventEl = document.getElementById('event-note'), drawnEl = document.getElementById('drawn');
  function readBack() {
    // What is drawn, as the SVG holds it (world coordinates, m).
    const lines = ['frame ' + frame + ' t ' + F.t[frame]];
    for (const d of drawers) {
      const n = d.node;
      if (n.style.display === 'none') { lines.push(d.kind + ' ' + d.name + ' hidden'); continue; }
      let coords;
      if (n.tagName === 'circle') coords = [n.getAttribute('cx'), n.getAttribute('cy')];
      else if (d.kind === 'slider') coords = [n.getAttribute('data-x'), n.getAttribute('data-y')];
      else if (n.tagName === 'line') coords = ['x1', 'y1', 'x2', 'y2'].map(a => n.getAttribute(a));
      else if (n.tagName === 'rect') coords = [n.getAttribute('x'), n.getAttribute('y')];
      else coords = n.getAttribute('points').split(' ').map(p => p.replace(',', ' '));
      lines.push(d.kind + ' ' + d.name + ' ' + coords.join(' '));
    }
    drawnEl.textContent = lines.join('\n');
  }
  function show(f) {
    f = Math.max(0, Math.min(N - 1, f));
    frame = f;
    const set = D.sets[F.set[f]];
    for (const d of drawers) {
      d.node.style.display = d.active && !d.active(set) ? 'none' : '';
      d.draw(f);
    }
    for (const place of grounds) place(f);
    slider.value = f;
    timeEl.textContent = 't = ' + F.t[f].toFixed(4) + ' s';
    const on = D.constraints.filter((c, k) => set[k] === 1);
    activeEl.textContent = 'Active: ' + S.active_rows[f] + ' rows (' + (on.join(', ') || 'none') + ')' +
      (D.forces.length ? '; forces: ' + (D.forces.filter((x, k) => set[nc + k] === 1).join(', ') || 'none') : '');
    const past = D.events.filter(e => e.frame <= f);
    eventEl.textContent = D.events.length === 0 ? 'No events in this scene.' :
      past.length === 0 ? 'No event yet (' + D.events.length + ' in the run).' :
      'Last event: ' + past[past.length - 1].names.replace(/;/g, ', ') + ' at t = ' + F.t[past[past.length - 1].frame] + ' s (' +
      past.length + ' of ' + D.events.length + ').';
    for (const p of plots) p.setCursor(F.t[f]);
    document.body.setAttribute('data-frame', f);
    readBack();
  }

  // ---- playing: real time times the speed, from the slider's frame, looping ----
  let playing = !params.has('t');
  let simT = F.t[0], last = null;
  const playButton = document.getElementById('play');
  const speedEl = document.getElementById('speed');
  function seek(f) {
    show(f);
    simT = F.t[frame];
  }
  function tick(now) {
    if (!playing) { last = null; return; }
    if (last !== null) {
      simT += ((now - last) / 1000) * Number(speedEl.value);
      if (simT > F.t[N - 1]) simT = F.t[0];
      let f = frame;
      if (F.t[f] > simT) f = 0;
      while (f + 1 < N && F.t[f + 1] <= simT) f++;
      if (f !== frame) show(f);
    }
    last = now;
    requestAnimationFrame(tick);
  }
  function setPlaying(on) {
    playing = on;
    playButton.textContent = on ? 'Pause' : 'Play';
    if (on) requestAnimationFrame(tick);
  }
  playButton.addEventListener('click', () => setPlaying(!playing));
  slider.addEventListener('input', () => seek(Number(slider.value)));
  seek(0);
  if (params.has('t')) {
    // As a user would: the slider moved, its own input handler draws the frame.
    slider.value = nearest(Number(params.get('t')));
    slider.dispatchEvent(new Event('input'));
  }
  setPlaying(playing);
  document.body.setAttribute('data-ready', '1');
})();

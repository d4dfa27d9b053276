// A sweep's report: per scene, the work-precision diagrams of sweep.csv (error and max |Phi| against the
// median wall time of a configuration's repeats, log-log; mean passes against h), one point per configuration,
// one curve per label. Hovering a point shows its settings and results in #details. URL hash #hover=K shows
// point K's (the order of data-index), for tests.
(function () {
  const D = STAGGER_DATA;
  const rows = D.rows.map(r => {
    const o = {};
    D.columns.forEach((c, i) => { o[c] = r[i]; });
    return o;
  });
  const esc = v => String(v).replace(/&/g, '&amp;').replace(/</g, '&lt;').replace(/>/g, '&gt;');
  const num = v => (v === '' || v === 'null' || v === undefined ? null : Number(v));
  const finished = s => s === 'ok' || s.indexOf('ok_with_warnings') === 0;
  const median = list => {
    const s = list.slice().sort((a, b) => a - b);
    return s.length % 2 ? s[(s.length - 1) / 2] : 0.5 * (s[s.length / 2 - 1] + s[s.length / 2]);
  };
  // scene -> label -> parameter (rtol where > 0, else h) -> the rows of its repeats
  const scenes = new Map();
  for (const r of rows) {
    if (!finished(r.status)) continue;
    if (!scenes.has(r.scene)) scenes.set(r.scene, new Map());
    const labels = scenes.get(r.scene);
    if (!labels.has(r.label)) labels.set(r.label, new Map());
    const key = num(r.rtol) > 0 ? num(r.rtol) : num(r.h);
    const points = labels.get(r.label);
    if (!points.has(key)) points.set(key, []);
    points.get(key).push(r);
  }
  const app = document.getElementById('app');
  document.body.classList.add('sweep');
  const details = document.createElement('div');
  details.id = 'details';
  details.textContent = 'Hover a point to see its configuration.';
  app.appendChild(details);
  const configs = [];  // every plotted configuration, by data-index
  const shown = ['scene', 'label', 'method', 'iteration', 'transport', 'h', 'rtol', 'eps', 'tol', 'max_passes', 'predictor',
                 'status', 'steps', 'passes_mean', 'passes_max', 'nonconverged_steps', 'trajectory_error_max',
                 'max_constraint_violation', 'max_energy_drift', 'us_per_step', 'messages', 'rejected_steps'];
  function showConfig(k, node) {
    const c = configs[k];
    let html = '<b>' + esc(c.label) + '</b>, ' + (num(c.first.rtol) > 0 ? 'rtol ' + esc(c.first.rtol) : 'h ' + esc(c.first.h)) +
      ': median wall time ' + StaggerPlot.fmt(c.wall) + ' s of ' + c.rows.length + ' repeat(s)<table>';
    for (const name of shown) {
      if (c.first[name] !== undefined && c.first[name] !== '') html += '<tr><td>' + name + '</td><td>' + esc(c.first[name]) + '</td></tr>';
    }
    details.innerHTML = html + '</table>';
    details.setAttribute('data-index', k);
    for (const n of document.querySelectorAll('.sweep-point.selected')) n.classList.remove('selected');
    if (node) node.classList.add('selected');
  }
  for (const [scene, labels] of scenes) {
    const h2 = document.createElement('h2');
    h2.textContent = scene;
    app.appendChild(h2);
    const box = document.createElement('div');
    box.className = 'plots';
    box.style.display = 'flex';
    box.style.flexWrap = 'wrap';
    box.style.gap = '10px';
    app.appendChild(box);
    const curves = [];
    for (const [label, points] of labels) {
      const keys = Array.from(points.keys()).sort((a, b) => a - b);
      const curve = {name: label, ids: [], wall: [], error: [], phi: [], passes: [], h: [], fixed: true};
      for (const key of keys) {
        const list = points.get(key);
        const wall = median(list.map(r => num(r.wall_time_s)));
        curve.ids.push(configs.length);
        configs.push({label: label, rows: list, first: list[0], wall: wall});
        curve.wall.push(wall);
        curve.error.push(num(list[0].trajectory_error_max));
        curve.phi.push(num(list[0].max_constraint_violation));
        curve.passes.push(num(list[0].passes_mean));
        curve.h.push(key);
        if (num(list[0].rtol) > 0) curve.fixed = false;
      }
      curves.push(curve);
    }
    const hover = (s, i, node) => showConfig(s.ids[i], node);
    const plot = (title, xlabel, ylabel, xs, ys, list, ylog) => StaggerPlot.create(box, {
      title: title, xlabel: xlabel, ylabel: ylabel, xlog: true, ylog: ylog,
      series: list.map(c => ({name: c.name, x: c[xs], y: c[ys], points: true, ids: c.ids})), onHover: hover});
    if (curves.some(c => c.error.some(v => v !== null && v > 0))) {
      plot(scene + ': trajectory error against wall time', 'wall time (s)', 'max |q error|', 'wall', 'error', curves, true);
    }
    plot(scene + ': max |Phi| against wall time', 'wall time (s)', 'max |Phi|', 'wall', 'phi', curves, true);
    const fixed = curves.filter(c => c.fixed);
    if (fixed.length) plot(scene + ': passes per step against h', 'h (s)', 'mean passes', 'h', 'passes', fixed, false);
  }
  const failed = rows.filter(r => !finished(r.status));
  const table = document.createElement('details');
  table.className = 'runs';
  let html = '<summary>All ' + rows.length + ' runs (' + failed.length + ' failed or refused)</summary><table><tr>';
  for (const c of ['scene', 'label', 'h', 'rtol', 'eps', 'repeat', 'status', 'steps', 'trajectory_error_max', 'wall_time_s']) html += '<th>' + c + '</th>';
  html += '</tr>';
  for (const r of rows) {
    html += '<tr>';
    for (const c of ['scene', 'label', 'h', 'rtol', 'eps', 'repeat', 'status', 'steps', 'trajectory_error_max', 'wall_time_s']) {
      html += '<td>' + esc(r[c]) + '</td>';
    }
    html += '</tr>';
  }
  table.innerHTML = html + '</table>';
  app.appendChild(table);
  const params = new URLSearchParams(location.hash.replace(/^#/, ''));
  if (params.has('hover')) {
    // As the mouse would: the point's own mouseenter handler shows it.
    const node = document.querySelector('.sweep-point[data-index="' + Number(params.get('hover')) + '"]');
    if (node) node.dispatchEvent(new MouseEvent('mouseenter'));
  }
  document.body.setAttribute('data-points', configs.length);
  document.body.setAttribute('data-ready', '1');
})();

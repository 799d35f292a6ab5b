// The side panels: the demo's report, a session's views on the turntable, figures.
const SVG = 'http://www.w3.org/2000/svg';

function el(tag, attrs = {}, text) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (text !== undefined) e.textContent = text;
  return e;
}

function rows(table, items) {
  for (const [name, value] of items) {
    if (value === undefined || value === null || value === '') continue;
    const tr = el('tr');
    tr.append(el('td', {}, name), el('td', { class: 'num' }, value));
    table.append(tr);
  }
}

const mm = (m) => (m === null || m === undefined ? null : `${(m * 1000).toFixed(3)} mm`);
const pct = (x, d = 1) => (x === null || x === undefined ? null : `${(x * 100).toFixed(d)}%`);

export function showReport(container, report) {
  container.replaceChildren();
  const table = el('table');
  const acc = report.accuracy || {};
  const rel = acc.relative_to_diagonal || {};
  const tc = report.accuracy_true_calibration || {};
  const mesh = report.mesh || {};
  rows(table, [
    ['method', report.method],
    ['views', report.views],
    ['median error', acc.accuracy_median_m != null ? `${mm(acc.accuracy_median_m)} (${pct(rel.accuracy_median, 4)} of the diagonal)` : null],
    ['90th percentile', mm(acc.accuracy_p90_m)],
    ['completeness', acc.completeness != null ? `${pct(acc.completeness)} within ${mm(acc.threshold_m)}` : null],
    ['F-score', acc.f_score != null ? acc.f_score.toFixed(3) : null],
    ['with the true calibration', mm(tc.accuracy_median_m)],
    ['triangles', mesh.triangles],
    ['watertight', mesh.watertight === undefined ? null : (mesh.watertight ? 'yes' : 'no')],
    ['calibration', report.calibration_source],
    ['total time', report.timings_s && report.timings_s.total ? `${report.timings_s.total.toFixed(0)} s` : null],
  ]);
  container.append(table);
  const comparison = report.comparison || [];
  if (comparison.length > 1) {
    const t = el('table');
    const head = el('tr');
    for (const h of ['method', 'median mm', 'complete', 'F']) head.append(el('th', {}, h));
    t.append(head);
    for (const r of comparison) {
      const tr = el('tr');
      tr.append(el('td', {}, r.method), el('td', { class: 'num' }, r.median_mm != null ? r.median_mm.toFixed(3) : '-'),
        el('td', { class: 'num' }, pct(r.completeness) || '-'), el('td', { class: 'num' }, r.f_score != null ? r.f_score.toFixed(3) : '-'));
      t.append(tr);
    }
    container.append(el('h2', {}, 'methods'), t);
  }
}

export function showFacts(container, facts) {
  container.replaceChildren();
  const table = el('table');
  rows(table, facts);
  container.append(table);
}

export function showFigures(container, figures) {
  container.replaceChildren();
  for (const f of figures) {
    const fig = el('figure');
    fig.append(el('img', { src: `/files/${f.path}`, alt: f.label, loading: 'lazy' }), el('figcaption', {}, f.label));
    container.append(fig);
  }
}

// Each view: its first frame, its range scan's depth, its reported angle; and a top-down diagram
// of the platform with a dot where the camera looked from (the object turns, the camera stays).
export function showStations(list, svg, stations, onSelect) {
  list.replaceChildren();
  svg.replaceChildren();
  const platform = document.createElementNS(SVG, 'circle');
  platform.setAttribute('r', '80');
  platform.setAttribute('class', 'platform');
  svg.append(platform);
  const label = document.createElementNS(SVG, 'text');
  label.setAttribute('x', '-104'); label.setAttribute('y', '-98');
  label.textContent = 'seen from above; dots: camera directions';
  svg.append(label);
  const rowsByIndex = new Map(), dotsByIndex = new Map();
  for (const st of stations) {
    const row = el('div', { class: 'station', 'data-index': String(st.index) });
    const frame = st.frame ? el('img', { src: `/api/thumb/${st.frame}`, alt: `view ${st.index} frame`, loading: 'lazy' }) : el('div', {}, 'not captured');
    const depth = st.depth ? el('img', { src: `/api/depth/${st.depth}`, alt: `view ${st.index} depth` }) : el('div', { class: 'what' }, 'no range scan yet');
    const angle = st.angle_deg != null ? `${st.angle_deg.toFixed(2)}°` : '?';
    const what = el('div', {}, `view ${st.index}`);
    what.append(el('div', { class: 'what' }, `turntable at ${angle}${st.pose_source ? `; pose from the ${st.pose_source}` : ''}`));
    if (st.events && st.events.length) what.append(el('div', { class: 'what' }, st.events.join('; ')));
    row.append(frame, depth, what);
    row.addEventListener('click', () => onSelect(st.index));
    list.append(row);
    rowsByIndex.set(st.index, row);
    if (st.angle_deg != null) {
      // Where the camera stood in the object's frame: from its pose, else from the angle alone (the
      // object turns by +angle, so the camera moves by -angle around it; drawn from the -y side).
      const a = st.pose ? Math.atan2(st.pose[1][3], st.pose[0][3]) : -st.angle_deg * Math.PI / 180 - Math.PI / 2;
      const dot = document.createElementNS(SVG, 'circle');
      dot.setAttribute('cx', (92 * Math.cos(a)).toFixed(2));
      dot.setAttribute('cy', (-92 * Math.sin(a)).toFixed(2));
      dot.setAttribute('r', '5');
      dot.setAttribute('class', 'view');
      const title = document.createElementNS(SVG, 'title');
      title.textContent = `view ${st.index}: ${angle}`;
      dot.append(title);
      dot.addEventListener('click', () => onSelect(st.index));
      svg.append(dot);
      dotsByIndex.set(st.index, dot);
    }
  }
  return (index) => {
    for (const [i, r] of rowsByIndex) r.classList.toggle('selected', i === index);
    for (const [i, d] of dotsByIndex) d.classList.toggle('selected', i === index);
    const row = rowsByIndex.get(index);
    if (row) row.scrollIntoView({ block: 'nearest' });
  };
}

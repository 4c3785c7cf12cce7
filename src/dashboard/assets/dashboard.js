// evoadapt dashboard: live updates over server-sent events, sortable and filterable tables.
// Served from the binary; no other script runs on these pages (the Content-Security-Policy says so).
"use strict";

function text(el, value) {
  if (el) el.textContent = value;
}

function fmt(x) {
  return x === null || x === undefined ? "—" : Number(x).toFixed(3);
}

// Sorting: a click on a header sorts by that column, numerically where every cell is a number.
function makeSortable(table) {
  const head = table.tHead;
  if (!head) return;
  Array.from(head.rows[0].cells).forEach((th, column) => {
    th.addEventListener("click", () => {
      const body = table.tBodies[0];
      const rows = Array.from(body.rows);
      const ascending = th.dataset.sorted !== "asc";
      const key = (row) => (row.cells[column] ? row.cells[column].textContent.trim() : "");
      const numeric = rows.every((r) => key(r) === "—" || !isNaN(parseFloat(key(r))));
      rows.sort((a, b) => {
        let x = key(a), y = key(b), order;
        if (numeric) {
          x = parseFloat(x); y = parseFloat(y);
          order = (isNaN(x) ? -Infinity : x) - (isNaN(y) ? -Infinity : y);
        } else {
          order = x.localeCompare(y);
        }
        return ascending ? order : -order;
      });
      rows.forEach((r) => body.appendChild(r));
      Array.from(head.rows[0].cells).forEach((c) => delete c.dataset.sorted);
      th.dataset.sorted = ascending ? "asc" : "desc";
    });
  });
}

// Filtering: whitespace-separated terms, all of which a row must match. "name>x", "name<x", "name>=x",
// "name<=x" and "name=x" compare the column of that header; any other term is searched for in the row.
function applyFilter(input) {
  const table = document.getElementById(input.dataset.table);
  if (!table) return;
  const headers = Array.from(table.tHead.rows[0].cells).map((c) => c.textContent.trim());
  const terms = input.value.trim().split(/\s+/).filter((t) => t.length > 0).map((t) => {
    const m = t.match(/^([A-Za-z_]+)(>=|<=|>|<|=)(.+)$/);
    if (m && headers.indexOf(m[1]) >= 0) return { column: headers.indexOf(m[1]), op: m[2], value: m[3] };
    return { needle: t.toLowerCase() };
  });
  let shown = 0;
  Array.from(table.tBodies[0].rows).forEach((row) => {
    const ok = terms.every((t) => {
      if (t.needle !== undefined) return row.textContent.toLowerCase().includes(t.needle);
      const cell = row.cells[t.column] ? row.cells[t.column].textContent.trim() : "";
      const x = parseFloat(cell), y = parseFloat(t.value);
      if (t.op === "=") return cell === t.value || (!isNaN(x) && x === y);
      if (isNaN(x) || isNaN(y)) return false;
      return t.op === ">" ? x > y : t.op === "<" ? x < y : t.op === ">=" ? x >= y : x <= y;
    });
    row.hidden = !ok;
    if (ok) shown += 1;
  });
  const counter = input.parentElement.parentElement.querySelector(".shown");
  text(counter, String(shown));
}

// The overview: progress, rates and run rows of every campaign.
function followCampaigns(root) {
  const first = {};
  const source = new EventSource(root.dataset.live);
  source.addEventListener("progress", (event) => {
    const now = Date.now() / 1000;
    JSON.parse(event.data).forEach((c) => {
      const section = root.querySelector('[data-campaign="' + c.campaign_id + '"]');
      if (!section) return;
      text(section.querySelector(".evaluations"), String(c.evaluations_done));
      text(section.querySelector(".generations"), String(c.generations_done));
      const bar = section.querySelector("progress");
      if (bar) bar.value = c.evaluations_done;
      const start = first[c.campaign_id] || (first[c.campaign_id] = { t: now, done: c.evaluations_done });
      if (c.finished) {
        text(section.querySelector(".eta"), "finished");
      } else if (now - start.t >= 1 && c.evaluations_done > start.done) {
        const rate = (c.evaluations_done - start.done) / (now - start.t);
        text(section.querySelector(".rate"), rate.toFixed(0));
        const left = (c.evaluations_total - c.evaluations_done) / rate;
        text(section.querySelector(".eta"), left < 90 ? left.toFixed(0) + " s" : (left / 60).toFixed(1) + " min");
      }
      c.runs.forEach((r) => {
        const row = section.querySelector('[data-run="' + r.run_id + '"]');
        if (!row) return;
        text(row.querySelector(".status"), r.status + (r.failure ? " — " + r.failure : ""));
        text(row.querySelector(".generations-done"), r.generations_done + " / " + r.generations);
        text(row.querySelector(".best"), fmt(r.best_fitness));
      });
    });
  });
}

// A run page: its state, history rows and chart.
function followRun(root) {
  const source = new EventSource(root.dataset.live);
  source.addEventListener("run", (event) => {
    const data = JSON.parse(event.data);
    text(root.querySelector(".status"), data.run.status);
    text(root.querySelector(".generations-done"), data.run.generations_done + " / " + data.run.generations);
    text(root.querySelector(".best"), fmt(data.run.best_fitness));
    const reported = root.querySelector(".reported");
    if (reported && data.run.validated_genome_id !== null && !reported.querySelector("a")) {
      const link = document.createElement("a");
      link.href = "/genomes/" + data.run.validated_genome_id;
      link.textContent = String(data.run.validated_genome_id);
      reported.replaceChildren(link, document.createTextNode(", validation fitness " + fmt(data.run.validation_fitness)));
    }
    const body = document.querySelector("#history tbody");
    const chart = document.getElementById("history-chart");
    if (!body || !chart) return;
    // Increments: the rows from data.history_from on (a reconnected stream may send some again).
    const total = data.history_from + data.history.length;
    for (let i = body.rows.length; i < total; i += 1) {
      const g = data.history[i - data.history_from];
      if (!g) break;
      const row = body.insertRow();
      [g.generation, fmt(g.best_fitness), fmt(g.mean_fitness), fmt(g.min_fitness), fmt(g.std_fitness)].forEach((v) => {
        row.insertCell().textContent = String(v);
      });
      const link = document.createElement("a");
      link.href = "/genomes/" + g.best_genome_id;
      link.textContent = String(g.best_genome_id);
      row.insertCell().appendChild(link);
    }
    if (Number(chart.dataset.points) !== body.rows.length) {
      chart.dataset.points = String(body.rows.length);
      chart.src = "/runs/" + root.dataset.run + "/history.svg?n=" + body.rows.length;
      text(document.querySelector(".history-count"), String(body.rows.length));
    }
  });
}

document.addEventListener("DOMContentLoaded", () => {
  document.querySelectorAll("table.sortable").forEach(makeSortable);
  document.querySelectorAll("input[data-table]").forEach((input) => {
    input.addEventListener("input", () => applyFilter(input));
  });
  const campaigns = document.getElementById("campaigns");
  if (campaigns && campaigns.dataset.live) followCampaigns(campaigns);
  const run = document.getElementById("run");
  if (run && run.dataset.live) followRun(run);
  document.querySelectorAll("form.inline button[data-action=cancel]").forEach((button) => {
    button.form.addEventListener("submit", (event) => {
      if (!window.confirm("Cancel this run for good?")) event.preventDefault();
    });
  });
});

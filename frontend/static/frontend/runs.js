// Runs page: polls the project's run and synthetic-labeling progress and updates the bars in place.
// When a run finishes the page reloads (to show its accuracy and bundle), unless a form is being filled in.
// Each run's phase (queued, running, refitting, succeeded, failed, cancelled) is in data-phase; status.json sends it.
import { poll } from "./http.js";

const ACTIVE = new Set(["queued", "running", "refitting"]);

const root = document.querySelector("[data-runs-live]");
if (root) {
  const busy = () =>
    [...document.querySelectorAll("[data-run-status]")].some((el) => ACTIVE.has(el.dataset.phase)) ||
    [...document.querySelectorAll("[data-synthetic-labels]")].some((el) => el.dataset.busy === "true");
  const editing = () => {
    const el = document.activeElement;
    return el && el.form && [...el.form.elements].some((f) => f.value && f.type !== "hidden" && f.defaultValue !== f.value);
  };
  let reloading = false;
  const update = (data) => {
    let finishedNow = false;
    for (const r of data.runs) {
      for (const row of document.querySelectorAll(`[data-run="${r.id}"]`)) {
        const status = row.querySelector("[data-run-status]");
        if (status && ACTIVE.has(status.dataset.phase) && r.finished) finishedNow = true;
        if (status) {
          status.textContent = r.status_display;
          status.className = `badge badge-${r.status}`;
          status.dataset.phase = r.phase;
        }
        const bar = row.querySelector("[data-run-bar]");
        if (bar) bar.style.width = `${r.percent}%`;
        const epoch = row.querySelector("[data-run-epoch]");
        const refit = r.phase === "refitting";
        if (epoch && row.tagName === "TR") epoch.textContent = refit ? "refit on all pairs" : `${r.epoch} / ${r.max_epochs} epochs`;
        else if (epoch) epoch.textContent = r.phase === "queued" ? "Waiting for a train worker." : r.progress;
      }
    }
    for (const s of data.synthetic) {
      const row = document.querySelector(`[data-synthetic="${s.id}"]`);
      if (!row) continue;
      row.querySelector("[data-synthetic-bar]").style.width = `${s.percent}%`;
      const labels = row.querySelector("[data-synthetic-labels]");
      if (s.error && labels.dataset.busy === "true") finishedNow = true; // reload to show the error and its Retry
      labels.textContent = `${s.labels_given} of ${s.labels_requested}${s.busy ? " · labeling…" : ""}`;
      labels.dataset.busy = String(s.busy);
      row.querySelector("[data-synthetic-note]").textContent = s.note || "—";
    }
    if (finishedNow && !editing()) {
      reloading = true;
      window.location.reload();
    }
  };
  const more = (data) => data.runs.some((r) => !r.finished) || data.synthetic.some((s) => s.busy);
  if (busy()) poll(root.dataset.url, { intervalMs: 2000, onData: update, until: (data) => reloading || !more(data) });
}

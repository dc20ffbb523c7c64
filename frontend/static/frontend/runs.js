// Runs page: polls the project's run and synthetic-labeling progress and updates the bars in place.
// When a run finishes the page reloads (to show its accuracy and bundle), unless a form is being filled in.
const root = document.querySelector("[data-runs-live]");
if (root) {
  const url = root.dataset.url;
  const busy = () =>
    [...document.querySelectorAll("[data-run-status]")].some((el) => /Queued|Running/.test(el.textContent)) ||
    [...document.querySelectorAll("[data-synthetic-labels]")].some((el) => el.textContent.includes("labeling"));
  const editing = () => {
    const el = document.activeElement;
    return el && el.form && [...el.form.elements].some((f) => f.value && f.type !== "hidden" && f.defaultValue !== f.value);
  };
  const tick = async () => {
    const res = await fetch(url, { headers: { Accept: "application/json" } });
    if (!res.ok) return;
    const data = await res.json();
    let finishedNow = false;
    for (const r of data.runs) {
      for (const row of document.querySelectorAll(`[data-run="${r.id}"]`)) {
        const status = row.querySelector("[data-run-status]");
        if (status && /Queued|Running/.test(status.textContent) && r.finished) finishedNow = true;
        if (status) {
          status.textContent = r.status_display;
          status.className = `badge badge-${r.status}`;
        }
        const bar = row.querySelector("[data-run-bar]");
        if (bar) bar.style.width = `${r.percent}%`;
        const epoch = row.querySelector("[data-run-epoch]");
        const refit = r.progress.startsWith("Refitting");
        if (epoch && row.tagName === "TR") epoch.textContent = refit ? "refit on all pairs" : `${r.epoch} / ${r.max_epochs} epochs`;
        else if (epoch) epoch.textContent = r.status === "queued" ? "Waiting for a train worker." : r.progress;
      }
    }
    for (const s of data.synthetic) {
      const row = document.querySelector(`[data-synthetic="${s.id}"]`);
      if (!row) continue;
      row.querySelector("[data-synthetic-bar]").style.width = `${s.percent}%`;
      row.querySelector("[data-synthetic-labels]").textContent =
        `${s.labels_given} of ${s.labels_requested}${s.busy ? " · labeling…" : ""}`;
      row.querySelector("[data-synthetic-note]").textContent = s.note || "—";
    }
    const more = data.runs.some((r) => !r.finished) || data.synthetic.some((s) => s.busy);
    if (finishedNow && !editing()) {
      window.location.reload();
      return;
    }
    if (more) setTimeout(tick, 2000);
  };
  if (busy()) setTimeout(tick, 2000);
}

// Polls a project's clip counts and updates the progress block while clips render.
import { poll } from "./http.js";

const root = document.querySelector("[data-clip-progress]");
if (root) {
  const update = (c) => {
    root.querySelector('[data-count="ready"]').textContent = c.ready;
    root.querySelector('[data-count="pending"]').textContent = c.pending + c.rendering;
    root.querySelector('[data-count="failed"]').textContent = c.failed;
    root.querySelector("[data-bar]").style.width = `${c.total ? (100 * c.ready) / c.total : 0}%`;
    root.querySelector("[data-progress-label]").textContent = `${c.ready} of ${c.total} clips rendered`;
  };
  const c0 = root.querySelector('[data-count="pending"]').textContent;
  if (Number(c0) > 0) poll(root.dataset.url, { intervalMs: 2000, onData: update, until: (c) => c.pending + c.rendering <= 0 });
}

// Polls a project's clip counts and updates the progress block while clips render.
const root = document.querySelector("[data-clip-progress]");
if (root) {
  const url = root.dataset.url;
  const tick = async () => {
    const res = await fetch(url, { headers: { Accept: "application/json" } });
    if (!res.ok) return;
    const c = await res.json();
    root.querySelector('[data-count="ready"]').textContent = c.ready;
    root.querySelector('[data-count="pending"]').textContent = c.pending + c.rendering;
    root.querySelector('[data-count="failed"]').textContent = c.failed;
    root.querySelector("[data-bar]").style.width = `${c.total ? (100 * c.ready) / c.total : 0}%`;
    root.querySelector("[data-progress-label]").textContent = `${c.ready} of ${c.total} clips rendered`;
    if (c.pending + c.rendering > 0) setTimeout(tick, 2000);
  };
  const c0 = root.querySelector('[data-count="pending"]').textContent;
  if (Number(c0) > 0) setTimeout(tick, 2000);
}

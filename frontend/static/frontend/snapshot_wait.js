// The dashboard shows the stored quality snapshot and never computes one itself: this waits for a newer one.
// Before the first snapshot the page reloads when it is ready; afterwards it only says so (the PM may be reading).
import { poll } from "./http.js";

const asof = document.querySelector(".dash-asof[data-snapshot-url]");
if (asof) {
  const shown = asof.dataset.snapshotAt;
  const firstWait = asof.hasAttribute("data-reload-when-ready");
  poll(asof.dataset.snapshotUrl, {
    intervalMs: firstWait ? 2000 : 10000,
    onData: (data) => {
      if (!data.computed_at || data.computed_at === shown) return;
      if (firstWait) window.location.reload();
      else asof.querySelector(".dash-newer")?.removeAttribute("hidden");
    },
    until: (data) => Boolean(data.computed_at && data.computed_at !== shown),
  });
}

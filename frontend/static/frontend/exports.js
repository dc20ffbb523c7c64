// While an export builds, poll the project's exports and move its progress bar; reload once all are done.
import { poll } from "./http.js";

const table = document.querySelector("[data-exports]");
const busy = (s) => s === "pending" || s === "running";
if (table && [...table.querySelectorAll("[data-export]")].some((row) => busy(row.dataset.status))) {
  poll(table.dataset.url, {
    intervalMs: 1000,
    onData: (data) => {
      for (const e of data.exports) {
        const bar = table.querySelector(`[data-export="${e.id}"] [data-bar]`);
        if (bar) bar.style.width = `${Math.round(100 * e.progress)}%`;
      }
      if (!data.exports.some((e) => busy(e.status))) window.location.reload();
    },
    until: (data) => !data.exports.some((e) => busy(e.status)),
  });
}

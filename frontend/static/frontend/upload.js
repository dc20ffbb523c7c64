// Trajectory upload: send the form with XMLHttpRequest to show upload progress, then poll the new clips' render progress;
// the list of recent trajectories is refreshed from the page when the upload is stored and when its clips are done.
import { csrfToken, poll } from "./http.js";

/** Replace the recent-trajectories section with the one the server renders now. */
async function refreshRecent() {
  const current = document.querySelector("[data-recent-trajectories]");
  if (!current) return;
  try {
    const res = await fetch(window.location.pathname, { headers: { Accept: "text/html" }, credentials: "same-origin" });
    if (!res.ok) return;
    const doc = new DOMParser().parseFromString(await res.text(), "text/html");
    const fresh = doc.querySelector("[data-recent-trajectories]");
    if (fresh) current.replaceWith(document.importNode(fresh, true));
  } catch {
    // the list stays as it was; a reload shows the new row
  }
}

const form = document.querySelector("[data-upload-form]");
const box = document.querySelector("[data-upload-status]");
if (form && box) {
  const $ = (sel) => box.querySelector(sel);
  const showError = (field, text) => {
    const slot = form.querySelector(`[data-error-for="${field}"]`) || form.querySelector('[data-error-for="file"]');
    slot.textContent = text;
    slot.hidden = false;
  };
  form.addEventListener("submit", (event) => {
    event.preventDefault();
    for (const slot of form.querySelectorAll("[data-error-for]")) slot.hidden = true;
    const button = form.querySelector("button[type=submit]");
    button.disabled = true;
    box.hidden = false;
    $("[data-upload-message]").textContent = "";
    $("[data-upload-label]").textContent = "0%";
    $("[data-upload-bar]").style.width = "0%";
    for (const el of box.querySelectorAll("[data-render-block]")) el.hidden = true;
    const xhr = new XMLHttpRequest();
    xhr.open("POST", form.action || window.location.href);
    xhr.setRequestHeader("X-CSRFToken", csrfToken());
    xhr.setRequestHeader("Accept", "application/json");
    xhr.responseType = "json";
    xhr.upload.addEventListener("progress", (e) => {
      if (!e.lengthComputable) return;
      const pct = Math.round((100 * e.loaded) / e.total);
      $("[data-upload-bar]").style.width = `${pct}%`;
      $("[data-upload-label]").textContent = `${pct}% of ${(e.total / 1024).toFixed(0)} KiB`;
    });
    xhr.addEventListener("load", () => {
      button.disabled = false;
      const data = xhr.response || {};
      if (xhr.status !== 201) {
        $("[data-upload-label]").textContent = "refused";
        showError(data.field || "file", data.detail || `The server answered ${xhr.status}; try again.`);
        return;
      }
      $("[data-upload-bar]").style.width = "100%";
      $("[data-upload-label]").textContent = "done";
      $("[data-upload-message]").textContent = data.message;
      form.reset();
      for (const el of box.querySelectorAll("[data-render-block]")) el.hidden = false;
      const update = (c) => {
        $("[data-render-bar]").style.width = `${c.total ? (100 * c.ready) / c.total : 0}%`;
        $("[data-render-label]").textContent =
          `${c.ready} of ${c.total} clips ready` + (c.failed ? `, ${c.failed} failed` : "");
      };
      update({ ready: 0, total: data.segments, failed: 0 });
      refreshRecent();
      poll(`${form.dataset.progressUrl}?trajectory=${data.trajectory}`, {
        intervalMs: 1000,
        onData: (c) => {
          update(c);
          if (c.pending + c.rendering <= 0) refreshRecent();
        },
        until: (c) => c.pending + c.rendering <= 0,
      });
    });
    xhr.addEventListener("error", () => {
      button.disabled = false;
      showError("file", "The upload did not reach the server; check the connection and try again.");
    });
    xhr.send(new FormData(form));
  });
}

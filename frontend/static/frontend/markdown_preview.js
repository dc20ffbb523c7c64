// Live preview of a project's Markdown instructions: the server renders (and sanitises) what annotators will see.
import { csrfToken } from "./http.js";

const source = document.querySelector("[data-markdown-source]");
const target = document.querySelector("[data-markdown-preview]");
if (source && target) {
  let timer = null;
  let sent = 0;
  const refresh = async () => {
    const mine = ++sent;
    const body = new URLSearchParams({ text: source.value });
    try {
      const res = await fetch(target.dataset.url, {
        method: "POST",
        credentials: "same-origin",
        headers: { "X-CSRFToken": csrfToken(), Accept: "application/json" },
        body,
      });
      const data = await res.json();
      if (mine !== sent) return; // a newer preview is on its way
      if (res.ok) target.innerHTML = data.html; // sanitised by the server (frontend/markdown.py)
      else target.textContent = data.detail || "The preview is not available.";
    } catch {
      if (mine === sent) target.dataset.stale = "true";
    }
  };
  source.addEventListener("input", () => {
    clearTimeout(timer);
    timer = setTimeout(refresh, 250);
  });
}

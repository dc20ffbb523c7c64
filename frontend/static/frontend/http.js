// Shared HTTP helpers for the pages' modules: the CSRF token, a v4 UUID, a JSON POST retried on failure, polling.

/** The CSRF token from Django's csrftoken cookie (or the page's hidden input). */
export function csrfToken() {
  const m = document.cookie.match(/(?:^|;\s*)csrftoken=([^;]+)/);
  if (m) return decodeURIComponent(m[1]);
  return document.querySelector("input[name=csrfmiddlewaretoken]")?.value || "";
}

/** A random v4 UUID, also outside secure contexts where crypto.randomUUID is missing. */
export function uuid4() {
  if (crypto.randomUUID) return crypto.randomUUID();
  const b = crypto.getRandomValues(new Uint8Array(16));
  b[6] = (b[6] & 0x0f) | 0x40;
  b[8] = (b[8] & 0x3f) | 0x80;
  const h = [...b].map((x) => x.toString(16).padStart(2, "0")).join("");
  return `${h.slice(0, 8)}-${h.slice(8, 12)}-${h.slice(12, 16)}-${h.slice(16, 20)}-${h.slice(20)}`;
}

/**
 * POST a JSON body; network failures, 5xx and 429 are retried after each delay in retryMs, with the same body.
 *
 * Resolves to {outcome: "saved", response}, {outcome: "refused", response, data} when the server answers
 * another 4xx (data is its JSON body, or {}), or {outcome: "unreachable"} once every retry has failed.
 * onRetry(attempt) runs before each wait (attempt counts from 0).
 */
export async function postJsonWithRetry(url, body, { retryMs = [1000, 2000, 4000], onRetry = null } = {}) {
  for (let attempt = 0; ; attempt++) {
    let response = null;
    try {
      response = await fetch(url, {
        method: "POST",
        credentials: "same-origin",
        headers: { "Content-Type": "application/json", Accept: "application/json", "X-CSRFToken": csrfToken() },
        body: JSON.stringify(body),
      });
    } catch {
      response = null;
    }
    if (response && response.ok) return { outcome: "saved", response };
    if (response && response.status < 500 && response.status !== 429) {
      const data = await response.json().catch(() => ({}));
      return { outcome: "refused", response, data };
    }
    if (attempt >= retryMs.length) return { outcome: "unreachable" };
    onRetry?.(attempt);
    await new Promise((r) => setTimeout(r, retryMs[attempt]));
  }
}

/**
 * Fetch url as JSON every intervalMs (the first time after one interval) and hand each answer to onData,
 * until until(data) is true, the server answers with an error or the network fails. Returns a function that stops it.
 */
export function poll(url, { intervalMs = 2000, onData, until = () => false }) {
  let timer = null;
  let stopped = false;
  const tick = async () => {
    let data;
    try {
      const res = await fetch(url, { headers: { Accept: "application/json" } });
      if (!res.ok) return;
      data = await res.json();
    } catch {
      return; // the page shows what it had; a reload starts polling again
    }
    if (stopped) return;
    onData(data);
    if (!stopped && !until(data)) timer = setTimeout(tick, intervalMs);
  };
  timer = setTimeout(tick, intervalMs);
  return () => {
    stopped = true;
    clearTimeout(timer);
  };
}

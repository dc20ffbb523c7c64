// The comparison page: lease a pair, play it in lockstep, take the answer from a key or a button,
// send it in the background (retried with the same client id) and show the next pair at once:
// one lease ahead is always fetched and its clips preloaded while the current pair is on screen.
// Where the project requires watching (data-require-watching), the answer keys and buttons work
// only once both clips have played through once; the server refuses an earlier answer anyway.
import { csrfToken, poll, postJsonWithRetry, uuid4 } from "./http.js";
import { PairPlayer, bindPairKeys, instructionsToggle, preloadPair, toast } from "./pair_player.js";

/** Retry delays (ms) for an answer that did not reach the server. */
const RETRY_MS = [500, 1000, 2000, 4000, 8000, 10000, 10000, 15000, 15000, 30000];
/** A prefetched lease with less than this left is dropped and leased again. */
const LEASE_MARGIN_MS = 15_000;
/** While "All caught up" is on screen, the server is asked this often whether work has arrived. */
const EMPTY_POLL_MS = 5000;
/** The counts are fetched again from the server after this many answers (they are counted locally between). */
const PROGRESS_EVERY = 5;

/** What to tell an annotator who is refused work, by the server's code. */
const REFUSALS = {
  not_qualified: {
    title: "Qualification needed",
    next: "The test is a short set of comparisons with clear answers, on this same player. You see your score as soon as you submit it.",
    link: "qualification",
    linkText: "Take the qualification test",
  },
  paused: {
    title: "Your work here is paused",
    next: "Your project manager will review your work; you will be able to continue if the pause is lifted.",
    link: "home",
    linkText: "Back to the project page",
  },
  not_admitted: {
    title: "Not a member of this project",
    next: "Ask the project manager for a sign-up link to this project.",
    link: "site",
    linkText: "Back to your projects",
  },
  project_paused: {
    title: "This project is paused",
    next: "No work is being handed out on this project right now. Check back later.",
    link: "home",
    linkText: "Back to the project page",
  },
  removed: {
    title: "Removed from this project",
    next: "You can no longer work on this project. Ask the project manager if you think this is a mistake.",
    link: "site",
    linkText: "Back to your projects",
  },
};

class LabelPage {
  constructor(root) {
    this.root = root;
    this.urls = {
      next: root.dataset.nextUrl,
      submit: root.dataset.submitUrl,
      release: root.dataset.releaseUrl,
      home: root.dataset.homeUrl,
      site: root.dataset.siteUrl || "/",
      qualification: root.dataset.qualificationUrl,
    };
    this.requireWatching = root.dataset.requireWatching === "true";
    this.lastSend = null; // the answer in flight: the next lease waits for it (the server caps live leases)
    this.playerRoot = root.querySelector("[data-pair-player]");
    this.notice = root.querySelector("[data-notice]");
    this.status = root.querySelector("[data-stage-status]");
    this.counter = root.querySelector("[data-answer-count]");
    this.openCounter = root.querySelector("[data-open-count]");
    this.progressUrl = root.querySelector("[data-progress]")?.dataset.progressUrl;
    this.stopPolling = null;
    this.toasts = root.querySelector("[data-toasts]");
    this.dialog = root.querySelector("[data-instructions]");
    this.answerButtons = [...root.querySelectorAll("[data-answer]")];
    this.player = new PairPlayer(this.playerRoot, { autoplay: true });
    this.current = null; // the lease on screen
    this.next = null; // Promise of the one lease ahead
    this.held = new Set(); // tokens of leases not answered yet: given back when the page goes away
    // Answered today, from the server: a reload shows the same number.
    this.count = Number.parseInt(this.counter?.textContent || "0", 10) || 0;
    this.open = Number.parseInt(this.openCounter?.textContent || "0", 10) || 0;
    this.answeredHere = 0;
    this.sending = 0;
    this.state = null;
    this.bind();
  }

  bind() {
    for (const b of this.answerButtons) b.addEventListener("click", () => this.answer(b.dataset.answer));
    this.root.querySelector("[data-action=play]")?.addEventListener("click", () => this.player.toggle());
    this.root.querySelector("[data-action=slow]")?.addEventListener("click", () => this.player.toggleSlow());
    for (const b of this.root.querySelectorAll("[data-action=instructions]")) {
      b.addEventListener("click", () => instructionsToggle(this.dialog));
    }
    bindPairKeys((action) => {
      if (action === "instructions") return instructionsToggle(this.dialog);
      if (this.dialog?.open) return false;
      if (action === "play") return this.player.toggle();
      if (action === "slow") return this.player.toggleSlow();
      this.answer(action);
    });
    window.addEventListener("beforeunload", (e) => {
      if (this.sending > 0) e.preventDefault();
    });
    // Leaving the page (or closing the tab) frees its leases at once instead of after the lease time.
    window.addEventListener("pagehide", () => this.release([...this.held]));
    // Back on a page restored from the back-forward cache, its leases were given back: start afresh.
    window.addEventListener("pageshow", (e) => {
      if (e.persisted) window.location.reload();
    });
  }

  setState(state, message = "") {
    this.state = state;
    this.playerRoot.dataset.state = state;
    const answering = state === "ready";
    for (const b of this.answerButtons) b.disabled = !answering;
    if (this.status) this.status.textContent = message;
  }

  /** Show the server's counts (answered today, pairs still open to this annotator). */
  showProgress({ answered_today, open }) {
    if (Number.isFinite(answered_today)) this.count = Math.max(answered_today, this.count);
    if (Number.isFinite(open)) this.open = open;
    this.counter.textContent = String(this.count);
    if (this.openCounter) this.openCounter.textContent = String(this.open);
  }

  /** Ask the server for the counts again (best effort). */
  async refreshProgress() {
    if (!this.progressUrl) return;
    try {
      const res = await fetch(this.progressUrl, { headers: { Accept: "application/json" } });
      if (res.ok) this.showProgress(await res.json());
    } catch {
      // keep the local counts
    }
  }

  async start() {
    this.setState("loading", "Loading clips…");
    this.show(await this.lease());
  }

  /** Ask the server for a pair; preload its clips when there is one. */
  async lease() {
    let res;
    try {
      res = await fetch(this.urls.next, {
        method: "POST",
        credentials: "same-origin",
        headers: { Accept: "application/json", "X-CSRFToken": csrfToken() },
      });
    } catch {
      return { kind: "error", message: "The server could not be reached. Check your connection and try again." };
    }
    if (res.status === 204) return { kind: "empty" };
    const data = await res.json().catch(() => ({}));
    if (res.ok && data.assignment) {
      this.held.add(data.assignment);
      const ttl = Date.parse(data.expires_at) - Date.parse(res.headers.get("Date") || new Date().toUTCString());
      return {
        kind: "work",
        lease: data,
        preload: preloadPair(data),
        expiresAt: performance.now() + (Number.isFinite(ttl) ? ttl : 5 * 60_000),
      };
    }
    if (res.status === 403 || res.status === 401) {
      return { kind: "refused", code: data.code || "not_allowed", detail: data.detail || "You may not work on this project." };
    }
    return { kind: "error", message: data.detail || `The server answered ${res.status}. Try again in a moment.` };
  }

  /** Put a lease on screen (or say why there is none) and fetch the one after it. */
  show(outcome) {
    if (outcome.kind !== "work") {
      this.current = null;
      this.player.destroy();
      this.showNotice(outcome);
      return;
    }
    const { lease, preload } = outcome;
    this.current = lease;
    this.notice.hidden = true;
    this.playerRoot.dataset.assignment = lease.assignment;
    this.setState("loading", "Loading clips…");
    this.player.load(lease, preload).then(
      (shown) => {
        if (!shown || this.current !== lease) return;
        if (!this.requireWatching || this.player.isWatched) return this.setState("ready");
        this.setState("watching", "Watch both clips to answer");
        this.player.watched.then(() => {
          if (this.current === lease && this.state === "watching") this.setState("ready");
        });
      },
      () => {
        if (this.current !== lease) return;
        toast(this.toasts, "This pair's clips could not be loaded, so it was skipped.", { kind: "error" });
        this.advance();
      },
    );
    if (!this.next) this.prefetch();
  }

  /** Lease the pair after this one and preload its clips; data-next on the player says how far it got. */
  prefetch() {
    // After the answer in flight is stored: the server holds at most the pair on screen and one ahead.
    const pending = Promise.resolve(this.lastSend)
      .catch(() => {})
      .then(() => this.lease());
    this.next = pending;
    const mark = (value) => {
      if (this.next === pending) this.playerRoot.dataset.next = value;
    };
    mark("loading");
    pending.then((outcome) => {
      if (outcome.kind !== "work") return mark(outcome.kind);
      outcome.preload.ready.then(
        () => mark("ready"),
        () => mark("error"),
      );
    });
  }

  /** Take an answer for the pair on screen and move on without waiting for the network. */
  answer(choice) {
    if (this.state !== "ready" || !this.current) return;
    const decision_ms = Math.max(0, Math.round(performance.now() - this.player.readyAt));
    const body = { assignment: this.current.assignment, choice, client_id: uuid4(), decision_ms };
    this.held.delete(body.assignment);
    this.count += 1;
    this.open = Math.max(0, this.open - 1);
    this.answeredHere += 1;
    this.counter.textContent = String(this.count);
    if (this.openCounter) this.openCounter.textContent = String(this.open);
    this.setState("submitting", "Loading the next pair…");
    this.lastSend = this.send(body);
    this.lastSend.then(() => {
      if (this.answeredHere % PROGRESS_EVERY === 0) this.refreshProgress();
    });
    this.advance();
  }

  async advance() {
    this.current = null;
    let outcome = await (this.next || this.lease());
    this.next = null;
    this.playerRoot.dataset.next = "none";
    if (outcome.kind === "work" && performance.now() > outcome.expiresAt - LEASE_MARGIN_MS) {
      outcome.preload.discard(); // its lease ran out while the previous pair was on screen
      this.release([outcome.lease.assignment]);
      outcome = await this.lease();
    } else if (outcome.kind === "empty" || outcome.kind === "error") {
      outcome = await this.lease(); // there may be work again since we last asked, or the network is back
    }
    this.show(outcome);
  }

  /** Give leases back (best effort: keepalive lets the request outlive the page). */
  release(tokens) {
    if (!tokens.length || !this.urls.release) return;
    for (const t of tokens) this.held.delete(t);
    fetch(this.urls.release, {
      method: "POST",
      keepalive: true,
      credentials: "same-origin",
      headers: { "Content-Type": "application/json", Accept: "application/json", "X-CSRFToken": csrfToken() },
      body: JSON.stringify({ assignments: tokens }),
    }).catch(() => {}); // an unreleased lease still frees itself when it expires
  }

  /** Send one answer; retry network failures and server errors with the same client id. */
  async send(body) {
    this.sending += 1;
    try {
      const sent = await postJsonWithRetry(this.urls.submit, body, {
        retryMs: RETRY_MS,
        onRetry: (attempt) => {
          if (attempt === 2) toast(this.toasts, "Connection trouble: still trying to save your answer…", { kind: "warn" });
        },
      });
      if (sent.outcome === "refused") {
        this.count -= 1;
        this.counter.textContent = String(this.count);
        toast(this.toasts, `Answer not saved: ${sent.data.detail || `the server answered ${sent.response.status}.`}`, { kind: "error" });
      } else if (sent.outcome === "unreachable") {
        toast(this.toasts, "An answer could not be sent: the server is unreachable. Reload the page when you are back online.", {
          kind: "error",
          ms: 15000,
        });
      }
    } finally {
      this.sending -= 1;
    }
  }

  /** While nothing is waiting, poll the counts; when pairs are open to this annotator again, go on by itself. */
  waitForWork() {
    if (!this.progressUrl || this.stopPolling) return;
    this.stopPolling = poll(this.progressUrl, {
      intervalMs: EMPTY_POLL_MS,
      onData: (data) => this.showProgress(data),
      until: (data) => data.open > 0,
    });
    // poll stops itself once work is open; then lease it.
    const check = setInterval(() => {
      if (this.state !== "empty") {
        clearInterval(check);
        return;
      }
      if (this.open > 0) {
        clearInterval(check);
        this.stopPolling?.();
        this.stopPolling = null;
        this.notice.hidden = true;
        this.start();
      }
    }, 500);
  }

  showNotice(outcome) {
    const n = this.notice;
    n.replaceChildren();
    const h = document.createElement("h2");
    const p = document.createElement("p");
    const actions = document.createElement("p");
    actions.className = "notice-actions";
    const link = (href, text, primary) => {
      const a = document.createElement("a");
      a.href = href;
      a.textContent = text;
      a.className = primary ? "button primary" : "button";
      actions.append(a);
      return a;
    };
    let focus = null;
    if (outcome.kind === "empty") {
      this.setState("empty");
      p.className = "notice-empty";
      p.textContent = "All caught up — no pairs are waiting for you right now.";
      const waiting = document.createElement("p");
      waiting.className = "muted notice-poll";
      waiting.dataset.polling = "";
      waiting.textContent = "This page checks for new pairs by itself and goes on as soon as there are some: you can leave it open.";
      n.append(p, waiting, actions);
      n.hidden = false;
      link(this.urls.home, "Back to the project page", true).focus();
      this.refreshProgress();
      this.waitForWork();
      return;
    } else if (outcome.kind === "refused") {
      this.setState("error");
      n.dataset.code = outcome.code;
      const what = REFUSALS[outcome.code] || { title: "You cannot work here right now", next: "", link: "site", linkText: "Back to your projects" };
      h.textContent = what.title;
      p.textContent = outcome.detail;
      p.className = "notice-detail";
      const nextStep = document.createElement("p");
      nextStep.className = "muted";
      nextStep.textContent = what.next;
      n.append(h, p, nextStep, actions);
      if (what.link === "qualification" && this.urls.qualification) {
        // Starting (or resuming) a test is a POST: a small form, so Enter on its button works.
        const form = document.createElement("form");
        form.method = "post";
        form.action = this.urls.qualification;
        form.className = "inline";
        const token = document.createElement("input");
        token.type = "hidden";
        token.name = "csrfmiddlewaretoken";
        token.value = csrfToken();
        focus = document.createElement("button");
        focus.type = "submit";
        focus.className = "primary";
        focus.textContent = what.linkText;
        form.append(token, focus);
        actions.append(form);
        link(this.urls.home, "Back to the project page", false);
      } else {
        focus = link(this.urls[what.link], what.linkText, true);
      }
      n.hidden = false;
      focus.focus();
      return;
    } else {
      this.setState("error");
      h.textContent = "Something went wrong";
      p.textContent = outcome.message;
      const retry = document.createElement("button");
      retry.type = "button";
      retry.className = "primary";
      retry.textContent = "Try again";
      retry.addEventListener("click", () => {
        n.hidden = true;
        this.start();
      });
      actions.append(retry);
      focus = retry;
    }
    n.append(h, p, actions);
    n.hidden = false;
    focus?.focus();
  }
}

const root = document.querySelector("[data-label-page]");
if (root) {
  const page = new LabelPage(root);
  page.start();
}

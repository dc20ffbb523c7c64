// The qualification test: a start screen with the instructions, then each item on the same lockstep
// player and keys as real work, "Item k of n", and a submit button once every answer is saved.
// Right and wrong are never shown here: only the server knows them, and it says so after submit.
import { postJsonWithRetry } from "./http.js";
import { PairPlayer, bindPairKeys, instructionsToggle, preloadPair, toast } from "./pair_player.js";

const RETRY_MS = [500, 1000, 2000, 4000, 8000, 10000, 15000];

function readItems() {
  const el = document.getElementById("qualification-items");
  let data = el ? JSON.parse(el.textContent) : [];
  if (typeof data === "string") data = data ? JSON.parse(data) : []; // given as a JSON string
  return [...data].sort((a, b) => a.position - b.position);
}

class QualificationTest {
  constructor(root) {
    this.root = root;
    this.items = readItems();
    this.total = this.items.length;
    this.answerUrl = (token) => root.dataset.answerUrlTemplate.replace("{token}", token);
    this.steps = Object.fromEntries([...root.querySelectorAll("[data-step]")].map((el) => [el.dataset.step, el]));
    this.playerRoot = root.querySelector("[data-pair-player]");
    this.status = root.querySelector("[data-stage-status]");
    this.toasts = root.querySelector("[data-toasts]");
    this.dialog = root.querySelector("[data-instructions]");
    this.answerButtons = [...root.querySelectorAll("[data-answer]")];
    this.submitButton = root.querySelector("[data-submit]");
    this.player = new PairPlayer(this.playerRoot, { autoplay: true });
    this.saved = new Set(this.items.filter((it) => it.answered).map((it) => it.token));
    this.sending = 0;
    this.index = -1;
    this.step = "start";
    this.preloaded = null; // {index, clips}
    this.bind();
    const firstOpen = this.firstUnanswered();
    if (firstOpen === -1 && this.total > 0) {
      this.showStep("done");
    } else if (firstOpen > 0) {
      root.querySelector("[data-start-label]").textContent = `Continue from item ${firstOpen + 1} of ${this.total}`;
    }
  }

  bind() {
    this.root.querySelector("[data-action=start]").addEventListener("click", () => this.begin());
    for (const b of this.answerButtons) b.addEventListener("click", () => this.answer(b.dataset.answer));
    this.root.querySelector("[data-action=play]")?.addEventListener("click", () => this.player.toggle());
    this.root.querySelector("[data-action=slow]")?.addEventListener("click", () => this.player.toggleSlow());
    for (const b of this.root.querySelectorAll("[data-action=instructions]")) {
      b.addEventListener("click", () => instructionsToggle(this.dialog));
    }
    bindPairKeys((action) => {
      if (action === "instructions") return instructionsToggle(this.dialog);
      if (this.dialog?.open || this.step !== "items") return false;
      if (action === "play") return this.player.toggle();
      if (action === "slow") return this.player.toggleSlow();
      this.answer(action);
    });
    // Enter starts the test, wherever the focus is on the start screen.
    document.addEventListener("keydown", (e) => {
      if (e.key !== "Enter" || e.repeat || this.step !== "start" || this.dialog?.open) return;
      if (e.target instanceof HTMLButtonElement || e.target instanceof HTMLAnchorElement) return; // they handle Enter
      e.preventDefault();
      this.begin();
    });
    window.addEventListener("beforeunload", (e) => {
      if (this.sending > 0) e.preventDefault();
    });
  }

  /** Not answered yet: neither saved on the server nor on its way there. */
  isOpen(i) {
    return !this.saved.has(this.items[i].token) && !this.items[i].answeredLocally;
  }

  firstUnanswered() {
    for (let i = 0; i < this.total; i++) if (this.isOpen(i)) return i;
    return -1;
  }

  showStep(step) {
    this.step = step;
    for (const [name, el] of Object.entries(this.steps)) el.hidden = name !== step;
    if (step === "done") this.refreshDone();
  }

  begin() {
    if (this.step !== "start") return;
    this.showStep("items");
    this.showItem(this.firstUnanswered());
  }

  setState(state, message = "") {
    this.state = state;
    this.playerRoot.dataset.state = state;
    for (const b of this.answerButtons) b.disabled = state !== "ready";
    if (this.status) this.status.textContent = message;
  }

  showItem(index) {
    if (index === -1) {
      this.player.destroy();
      this.showStep("done");
      return;
    }
    this.index = index;
    const item = this.items[index];
    const k = index + 1;
    this.root.querySelector("[data-progress-label]").textContent = `Item ${k} of ${this.total}`;
    this.root.querySelector("[data-progress-bar]").style.width = `${(100 * this.saved.size) / this.total}%`;
    this.playerRoot.dataset.item = item.token;
    this.setState("loading", "Loading clips…");
    const pre = this.preloaded?.index === index ? this.preloaded.clips : null;
    if (this.preloaded && !pre) this.preloaded.clips.discard();
    this.preloaded = null;
    this.player.load(item, pre).then(
      (shown) => {
        if (shown && this.index === index) this.setState("ready");
      },
      () => {
        if (this.index !== index) return;
        this.setState("error", "These clips could not be loaded. Reload the page to try again.");
      },
    );
    // Load the next open item's clips while this one is on screen.
    const after = this.nextOpen(index);
    if (after !== -1 && after !== index) this.preloaded = { index: after, clips: preloadPair(this.items[after]) };
  }

  /** The next item still to answer after index, not counting index itself. */
  nextOpen(index) {
    for (let i = index + 1; i < this.total; i++) if (this.isOpen(i)) return i;
    return this.firstUnanswered();
  }

  answer(choice) {
    if (this.state !== "ready" || this.index < 0) return;
    const item = this.items[this.index];
    const decision_ms = Math.max(0, Math.round(performance.now() - this.player.readyAt));
    this.setState("submitting", "Loading the next pair…");
    item.answeredLocally = true;
    this.send(item, { choice, decision_ms });
    this.showItem(this.nextOpen(this.index));
  }

  async send(item, body) {
    this.sending += 1;
    this.refreshDone();
    try {
      const sent = await postJsonWithRetry(this.answerUrl(item.token), body, { retryMs: RETRY_MS });
      if (sent.outcome === "saved") {
        this.saved.add(item.token);
      } else if (sent.outcome === "refused") {
        if (sent.data.code === "submitted") {
          window.location.reload(); // submitted elsewhere: the server shows the result instead
          return;
        }
        item.answeredLocally = false;
        toast(this.toasts, `Answer to item ${item.position} not saved: ${sent.data.detail || `the server answered ${sent.response.status}.`}`, {
          kind: "error",
        });
      } else {
        item.answeredLocally = false;
        toast(this.toasts, `Answer to item ${item.position} could not be sent. Check your connection; you will be asked it again.`, {
          kind: "error",
        });
      }
    } finally {
      this.sending -= 1;
      this.refreshDone();
    }
  }

  /** On the last screen: enable and focus Submit once every answer is saved, or go back to a lost one. */
  refreshDone() {
    if (this.step !== "done") return;
    const label = this.root.querySelector("[data-done-label]");
    const detail = this.root.querySelector("[data-done-detail]");
    const allSaved = this.saved.size === this.total;
    if (allSaved) {
      label.textContent = `All ${this.total} answered`;
      detail.textContent = "Submit the test to see your score and the items you got wrong.";
      this.submitButton.disabled = false;
      this.submitButton.focus();
      return;
    }
    this.submitButton.disabled = true;
    if (this.sending > 0) {
      label.textContent = `All ${this.total} answered`;
      detail.textContent = "Saving your last answers…";
      return;
    }
    // Some answer was refused or lost: ask it again.
    this.showStep("items");
    this.showItem(this.firstUnanswered());
  }
}

const root = document.querySelector("[data-qualification]");
if (root) new QualificationTest(root);

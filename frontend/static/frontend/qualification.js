// The qualification test: a start screen with the instructions, then one item at a time on the same
// lockstep player and keys as real work, "Item k of n", and a submit button once every answer is saved.
// The page holds no item before the test starts: it asks the server for each item after the previous
// answer is saved, so no item, clip URL or order is known ahead. Right and wrong are never shown here:
// only the server knows them, and it says so after submit.
import { postJsonWithRetry } from "./http.js";
import { PairPlayer, bindPairKeys, instructionsToggle, toast } from "./pair_player.js";

const RETRY_MS = [500, 1000, 2000, 4000, 8000, 10000, 15000];

class QualificationTest {
  constructor(root) {
    this.root = root;
    this.total = Number(root.dataset.total);
    this.answered = Number(root.dataset.answered || 0);
    this.nextUrl = root.dataset.nextUrl;
    // Where the project requires watching, an item's answer keys work once both clips played through once.
    this.requireWatching = root.dataset.requireWatching === "true";
    this.answerUrl = (token) => root.dataset.answerUrlTemplate.replace("{token}", token);
    this.steps = Object.fromEntries([...root.querySelectorAll("[data-step]")].map((el) => [el.dataset.step, el]));
    this.playerRoot = root.querySelector("[data-pair-player]");
    this.status = root.querySelector("[data-stage-status]");
    this.toasts = root.querySelector("[data-toasts]");
    this.dialog = root.querySelector("[data-instructions]");
    this.answerButtons = [...root.querySelectorAll("[data-answer]")];
    this.submitButton = root.querySelector("[data-submit]");
    this.player = new PairPlayer(this.playerRoot, { autoplay: true });
    this.item = null; // the item on screen
    this.sending = 0;
    this.step = "start";
    this.bind();
    if (this.total > 0 && this.answered >= this.total) {
      this.showStep("done");
    } else if (this.answered > 0) {
      root.querySelector("[data-start-label]").textContent = `Continue from item ${this.answered + 1} of ${this.total}`;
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

  showStep(step) {
    this.step = step;
    for (const [name, el] of Object.entries(this.steps)) el.hidden = name !== step;
    if (step === "done") this.refreshDone();
  }

  begin() {
    if (this.step !== "start") return;
    this.showStep("items");
    this.fetchNext();
  }

  setState(state, message = "") {
    this.state = state;
    this.playerRoot.dataset.state = state;
    for (const b of this.answerButtons) b.disabled = state !== "ready";
    if (this.status) this.status.textContent = message;
  }

  /** Ask the server for the item to show now (the next one, once the previous answer is saved). */
  async fetchNext() {
    this.setState("loading", "Loading the next item…");
    this.sending += 1;
    let sent;
    try {
      sent = await postJsonWithRetry(this.nextUrl, {}, { retryMs: RETRY_MS });
    } finally {
      this.sending -= 1;
    }
    if (sent.outcome === "refused") {
      if (sent.data.code === "submitted") {
        window.location.reload(); // submitted elsewhere: the server shows the result instead
        return;
      }
      this.setState("error", sent.data.detail || `The server answered ${sent.response.status}. Reload the page to try again.`);
      return;
    }
    if (sent.outcome !== "saved") {
      this.setState("error", "The server could not be reached. Check your connection, then reload the page.");
      return;
    }
    const data = await sent.response.json();
    this.answered = data.answered;
    if (data.done) {
      this.item = null;
      this.player.destroy();
      this.showStep("done");
      return;
    }
    this.showItem(data.item);
  }

  showItem(item) {
    this.item = item;
    this.root.querySelector("[data-progress-label]").textContent = `Item ${item.position} of ${this.total}`;
    this.root.querySelector("[data-progress-bar]").style.width = `${(100 * this.answered) / this.total}%`;
    this.playerRoot.dataset.item = item.token;
    this.setState("loading", "Loading clips…");
    this.player.load(item).then(
      (shown) => {
        if (!shown || this.item !== item) return;
        if (!this.requireWatching || this.player.isWatched) return this.setState("ready");
        this.setState("watching", "Watch both clips to answer");
        this.player.watched.then(() => {
          if (this.item === item && this.state === "watching") this.setState("ready");
        });
      },
      () => {
        if (this.item !== item) return;
        this.setState("error", "These clips could not be loaded. Reload the page to try again.");
      },
    );
  }

  /** Save the answer to the item on screen; the next item is asked for once the server has it. */
  async answer(choice) {
    if (this.state !== "ready" || !this.item) return;
    const item = this.item;
    const decision_ms = Math.max(0, Math.round(performance.now() - this.player.readyAt));
    this.setState("submitting", "Saving your answer…");
    this.sending += 1;
    let sent;
    try {
      sent = await postJsonWithRetry(this.answerUrl(item.token), { choice, decision_ms }, { retryMs: RETRY_MS });
    } finally {
      this.sending -= 1;
    }
    if (sent.outcome === "saved" || (sent.outcome === "refused" && sent.data.code === "answered")) {
      this.fetchNext();
      return;
    }
    if (sent.outcome === "refused" && sent.data.code === "submitted") {
      window.location.reload();
      return;
    }
    const why =
      sent.outcome === "refused"
        ? sent.data.detail || `the server answered ${sent.response.status}.`
        : "it could not be sent. Check your connection and answer again.";
    toast(this.toasts, `Answer to item ${item.position} not saved: ${why}`, { kind: "error" });
    this.setState("ready");
  }

  /** On the last screen: enable and focus Submit. */
  refreshDone() {
    this.root.querySelector("[data-done-label]").textContent = `All ${this.total} answered`;
    this.root.querySelector("[data-done-detail]").textContent = "Submit the test to see your score and the items you got wrong.";
    this.submitButton.disabled = false;
    this.submitButton.focus();
  }
}

const root = document.querySelector("[data-qualification]");
if (root) new QualificationTest(root);

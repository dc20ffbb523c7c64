// Copy buttons: a button with data-copy="<selector of an input>" copies its value and says so.
for (const button of document.querySelectorAll("[data-copy]")) {
  const input = document.querySelector(button.dataset.copy);
  const status = button.parentElement.querySelector("[data-copy-status]");
  input?.addEventListener("focus", () => input.select());
  button.addEventListener("click", async () => {
    input.select();
    let ok = false;
    try {
      await navigator.clipboard.writeText(input.value);
      ok = true;
    } catch {
      ok = document.execCommand?.("copy") ?? false; // outside secure contexts
    }
    if (status) status.textContent = ok ? "Copied." : "Select the text and copy it with Ctrl+C.";
  });
}

// Copy buttons: <button data-copy="ID"> copies the value of the input with that id and says so, in a
// [data-copy-status] element beside it when there is one, else on the button for two seconds.
for (const button of document.querySelectorAll("[data-copy]")) {
  const input = document.getElementById(button.dataset.copy);
  const status = button.parentElement.querySelector("[data-copy-status]");
  button.addEventListener("click", async () => {
    input.select();
    let ok = false;
    try {
      await navigator.clipboard.writeText(input.value);
      ok = true;
    } catch {
      ok = document.execCommand?.("copy") ?? false; // outside secure contexts
    }
    if (status) {
      status.textContent = ok ? "Copied." : "Select the text and copy it with Ctrl+C.";
      return;
    }
    const label = button.textContent;
    button.textContent = ok ? "Copied" : "Press Ctrl+C";
    setTimeout(() => (button.textContent = label), 2000);
  });
}

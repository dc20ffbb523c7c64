// Selects the text of an input marked data-select-on-focus when it gets focus (the token secret),
// instead of an inline onfocus handler, which the Content-Security-Policy refuses.
for (const input of document.querySelectorAll("input[data-select-on-focus]")) {
  input.addEventListener("focus", () => input.select());
  if (document.activeElement === input) input.select();
}

// Redoc's bundle draws a "by Redocly" logo from cdn.redoc.ly and has no option to turn it off.
// Loaded before the bundle: any image pointed outside this site is pointed at nothing instead (the
// logo hides itself when it fails), so the API docs contact nothing but this site.
(() => {
  const outside = (v) => typeof v === "string" && /^https?:\/\//i.test(v) && !v.startsWith(location.origin);
  const setAttribute = Element.prototype.setAttribute;
  Element.prototype.setAttribute = function (name, value) {
    if (this instanceof HTMLImageElement && name === "src" && outside(value)) value = "data:,";
    return setAttribute.call(this, name, value);
  };
  const src = Object.getOwnPropertyDescriptor(HTMLImageElement.prototype, "src");
  Object.defineProperty(HTMLImageElement.prototype, "src", {
    ...src,
    set(value) { src.set.call(this, outside(value) ? "data:," : value); },
  });
})();

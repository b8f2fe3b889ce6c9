// A small offline page for /openapi.json: every operation, its parameters, and a form to try it.
const main = document.getElementById("docs");
const el = (tag, text, cls) => { const e = document.createElement(tag); if (text !== undefined) e.textContent = text; if (cls) e.className = cls; return e; };

function schemaText(s = {}) {
  if (s.anyOf) return s.anyOf.map(schemaText).join(" | ");
  let t = s.type || "any";
  const lim = [];
  for (const k of ["minimum", "maximum", "minLength", "maxLength"]) if (s[k] !== undefined) lim.push(`${k} ${s[k]}`);
  if (s.default !== undefined) lim.push(`default ${JSON.stringify(s.default)}`);
  return lim.length ? `${t} (${lim.join(", ")})` : t;
}

async function main_() {
  const spec = await (await fetch("/openapi.json")).json();
  document.getElementById("scene").textContent = `${spec.info.title} ${spec.info.version}`;
  main.replaceChildren(el("p", spec.info.summary || ""));
  for (const [path, ops] of Object.entries(spec.paths)) {
    for (const [method, op] of Object.entries(ops)) {
      const box = el("section", undefined, "op");
      const h = el("h3");
      h.append(el("span", method.toUpperCase(), "method"), document.createTextNode(path));
      box.append(h, el("p", op.summary || ""));
      const params = op.parameters || [];
      const form = el("form");
      if (params.length) {
        const table = el("table");
        table.append(Object.assign(el("tr"), { innerHTML: "<th>parameter</th><th>in</th><th>type</th><th>description</th>" }));
        for (const p of params) {
          const tr = el("tr");
          tr.append(el("td", p.name + (p.required ? " *" : "")), el("td", p.in), el("td", schemaText(p.schema)), el("td", p.description || (p.schema && p.schema.description) || ""));
          table.append(tr);
          const input = el("input");
          input.name = p.name; input.placeholder = p.name; input.dataset.in = p.in;
          form.append(input);
        }
        box.append(table);
      }
      const out = el("pre");
      out.hidden = true;
      const go = el("button", "try");
      form.append(go);
      form.addEventListener("submit", async (e) => {
        e.preventDefault();
        let url = path;
        const q = new URLSearchParams();
        for (const input of form.querySelectorAll("input")) {
          if (!input.value) continue;
          if (input.dataset.in === "path") url = url.replace(`{${input.name}}`, encodeURIComponent(input.value));
          else q.set(input.name, input.value);
        }
        const res = await fetch(`${url}?${q}`);
        const type = res.headers.get("content-type") || "";
        out.textContent = `${res.status} ${res.statusText}\n` + (type.includes("json") ? JSON.stringify(await res.json(), null, 1).slice(0, 20000) : `${(await res.arrayBuffer()).byteLength} bytes of ${type}`);
        out.hidden = false;
      });
      box.append(form, out);
      main.append(box);
    }
  }
}
main_().catch((err) => { main.textContent = `cannot read /openapi.json: ${err.message}`; });

// Run the Khronos glTF-Validator on one .glb/.gltf file and print its JSON report.
// Usage: node tools/validate_gltf.mjs FILE.glb
import fs from "node:fs";
import path from "node:path";
import { createRequire } from "node:module";

const require = createRequire(import.meta.url);
const validator = require("gltf-validator");

const file = process.argv[2];
if (!file) {
  console.error("usage: node tools/validate_gltf.mjs FILE.glb");
  process.exit(2);
}
const data = new Uint8Array(fs.readFileSync(file));
const dir = path.dirname(path.resolve(file));
const report = await validator.validateBytes(data, {
  uri: path.basename(file),
  maxIssues: 0,
  externalResourceFunction: (uri) =>
    new Promise((resolve, reject) => {
      fs.readFile(path.join(dir, decodeURIComponent(uri)), (err, buf) => (err ? reject(err.toString()) : resolve(new Uint8Array(buf))));
    }),
});
process.stdout.write(JSON.stringify(report));

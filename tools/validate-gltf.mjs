// Validate glTF/GLB files with the Khronos glTF Validator and print its JSON reports.
//
// Usage: node tools/validate-gltf.mjs FILE...
// Prints one JSON array with the validator's report of each file (in argument order) and exits
// 0 when no file has an error, 1 when one has, 2 when a file cannot be read or parsed at all.
import { readFile } from "node:fs/promises";
import { basename } from "node:path";
import { createRequire } from "node:module";

const require = createRequire(import.meta.url);
const validator = require("./node_modules/gltf-validator");

async function validate(path) {
  const data = await readFile(path);
  const report = await validator.validateBytes(new Uint8Array(data), {
    uri: basename(path),
    maxIssues: 1000,
  });
  report.path = path;
  return report;
}

const paths = process.argv.slice(2);
if (paths.length === 0) {
  console.error("usage: node tools/validate-gltf.mjs FILE...");
  process.exit(2);
}
let reports;
try {
  reports = await Promise.all(paths.map(validate));
} catch (error) {
  console.error(`validate-gltf: ${error}`);
  process.exit(2);
}
console.log(JSON.stringify(reports, null, 2));
process.exit(reports.some((report) => report.issues.numErrors > 0) ? 1 : 0);

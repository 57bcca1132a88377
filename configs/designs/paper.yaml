# The observer gain printed in §5.1 of El-Shaer & Bajodah (fmincon result), an input here:
# it is evaluated by our own code, never copied into an output.
L: [1561.3, 15.174, 121.18, 144.91, -163.2]
realization: tf2ss
source: "paper §5.1"

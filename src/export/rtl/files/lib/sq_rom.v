// A read-only memory of DEPTH words, read synchronously (a clock's latency), loaded
// from FILE ($readmemh: one hex word a line). BLOCK_RAM picks block RAM or LUTRAM
// (distributed), the folding's ram_style, as Vivado's and Yosys's ram_style attribute.
`default_nettype none
module sq_rom #(
  parameter integer WIDTH = 8,
  parameter integer DEPTH = 1,
  parameter integer BLOCK_RAM = 0,
  parameter FILE = "rom.memh",
  parameter integer AW = DEPTH > 1 ? $clog2(DEPTH) : 1  // derived
) (
  input  wire             ap_clk,
  input  wire [AW-1:0]    addr,
  output wire [WIDTH-1:0] data
);
  reg [WIDTH-1:0] q;
  assign data = q;
  generate
    if (BLOCK_RAM != 0) begin : g_block
      (* rom_style = "block" *) reg [WIDTH-1:0] mem [0:DEPTH-1];
      initial $readmemh(FILE, mem);
      always @(posedge ap_clk) q <= mem[addr];
    end else begin : g_distributed
`ifdef YOSYS
      // Yosys 0.23 maps no ROM to LUTRAM: as LUT logic, which is what a distributed ROM is.
      (* rom_style = "logic" *) reg [WIDTH-1:0] mem [0:DEPTH-1];
`else
      (* rom_style = "distributed" *) reg [WIDTH-1:0] mem [0:DEPTH-1];
`endif
      initial $readmemh(FILE, mem);
      always @(posedge ap_clk) q <= mem[addr];
    end
  endgenerate
endmodule
`default_nettype wire
